"""Where the batch simulator's work runs: forked worker processes, threads, or the caller.

Runs are independent, so a block of them needs nothing from another: a forked
child steps its block and writes its results into anonymous shared memory,
where the parent reads them. Knows nothing of the model; imports numpy and the
standard library only.
"""

from __future__ import annotations

import mmap
import os
import signal
import threading
import traceback
from collections.abc import Callable

import numpy as np


def can_fork() -> bool:
    """Forking is safe here: a POSIX fork, and no other Python thread holding locks."""
    return hasattr(os, "fork") and threading.active_count() == 1


def shared_zeros(shape, dtype) -> np.ndarray:
    """Zeros in anonymous shared memory: what a forked child writes, the parent reads."""
    dtype = np.dtype(dtype)
    size = int(np.prod(shape)) * dtype.itemsize
    buffer = mmap.mmap(-1, max(size, 1))  # MAP_SHARED | MAP_ANONYMOUS: zero-filled, lazy
    return np.frombuffer(buffer, dtype=dtype, count=int(np.prod(shape))).reshape(shape)


def run_forked(jobs: int, job: Callable[[int], None]) -> None:
    """``job(0)`` in this process and ``job(1) .. job(jobs - 1)`` each in a forked child.

    A child leaves without cleanup once its job is done; its results must be in
    shared memory. If any job fails, the others are stopped and RuntimeError
    carries the first child's traceback (this process's own error is raised as is).
    """
    children, failures = [], []
    try:
        for w in range(1, jobs):
            read_end, write_end = os.pipe()
            pid = os.fork()
            if pid == 0:  # the child: do its job, report, and leave without cleanup
                os.close(read_end)
                status = 0
                try:
                    job(w)
                except BaseException:
                    os.write(write_end, traceback.format_exc().encode())
                    status = 1
                os._exit(status)
            os.close(write_end)
            children.append((pid, read_end))
        job(0)
    except BaseException:
        for pid, _ in children:
            os.kill(pid, signal.SIGTERM)
        raise
    finally:
        for pid, read_end in children:
            with os.fdopen(read_end, "rb") as pipe:
                message = pipe.read().decode(errors="replace")
            _, status = os.waitpid(pid, 0)
            if status:
                failures.append(message or f"exit status {status}")
    if failures:
        raise RuntimeError(f"a simulation worker process failed:\n{failures[0]}")


class Serial:
    """A stand-in for the thread pool when one thread does everything."""

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        return None

    @staticmethod
    def map(fn, *items):
        return map(fn, *items)
