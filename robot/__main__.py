"""`python -m robot`: run one robot process (the orchestrator and `swarm robot` start these)."""

from __future__ import annotations

import argparse
import sys

from environment import pki
from environment.acl import robot_name
from environment.errors import PkiError
from robot.node import run_robot


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m robot", description=__doc__)
    parser.add_argument(
        "--connect", required=True, help="the environment's endpoint, e.g. tcp/127.0.0.1:7447"
    )
    parser.add_argument("--run-id", required=True, help="the run to join")
    parser.add_argument("--id", type=int, required=True, help="this robot's id (>= 0)")
    parser.add_argument("--lease-ms", type=int, help="Zenoh lease: how soon a dead link is seen")
    parser.add_argument("--pki", help="a secure run's certificates (swarm pki init)")
    parser.add_argument("--state-dir", help="where it keeps its state for a restart")
    parser.add_argument("--restore", action="store_true", help="it restarts: take its kept state")
    args = parser.parse_args(argv)
    if args.id < 0:
        parser.error(f"--id must be >= 0: {args.id}")
    tls = None
    if args.pki:
        try:
            tls = pki.files(args.pki, robot_name(args.id))
        except PkiError as err:
            parser.error(str(err))
    return run_robot(
        args.connect, args.run_id, args.id, args.lease_ms, tls, args.state_dir, args.restore
    )


if __name__ == "__main__":
    sys.exit(main())
