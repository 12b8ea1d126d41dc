"""`python -m robot`: run one robot process (the orchestrator and `swarm robot` start these)."""

from __future__ import annotations

import argparse
import sys

from robot.node import run_robot


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m robot", description=__doc__)
    parser.add_argument(
        "--connect", required=True, help="the environment's endpoint, e.g. tcp/127.0.0.1:7447"
    )
    parser.add_argument("--run-id", required=True, help="the run to join")
    parser.add_argument("--id", type=int, required=True, help="this robot's id (>= 0)")
    parser.add_argument("--lease-ms", type=int, help="Zenoh lease: how soon a dead link is seen")
    args = parser.parse_args(argv)
    if args.id < 0:
        parser.error(f"--id must be >= 0: {args.id}")
    return run_robot(args.connect, args.run_id, args.id, args.lease_ms)


if __name__ == "__main__":
    sys.exit(main())
