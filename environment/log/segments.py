"""A run's log files: its segments (``<run>.mcap``, then ``<run>.r1.mcap``, ...) and the
``/checkpoint`` topic a resumed segment starts from (swarm.environment.hub.checkpoint
writes and restores it). Standard library only.
"""

from __future__ import annotations

from pathlib import Path

CHECKPOINT = "/checkpoint"


def segment_paths(log_dir, run_id: str) -> list[Path]:
    """The log segments of run ``run_id`` in ``log_dir``, in order: ``<run>.mcap``, then
    ``<run>.r1.mcap``, ``<run>.r2.mcap``, ... as far as they go without a gap."""
    base = Path(log_dir) / f"{run_id}.mcap"
    out = [base] if base.exists() else []
    n = 1
    while (nxt := Path(log_dir) / f"{run_id}.r{n}.mcap").exists():
        out.append(nxt)
        n += 1
    return out


def next_segment(log_dir, run_id: str) -> tuple[Path, int]:
    """Where the next segment of run ``run_id`` goes (and its number)."""
    n = len(segment_paths(log_dir, run_id))
    return Path(log_dir) / f"{run_id}.r{n}.mcap", n
