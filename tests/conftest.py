"""For the whole suite: it behaves the same however it was started.

The package's bytecode is compiled once, here, as a wheel's install does: a machine
with PYTHONDONTWRITEBYTECODE set (this one has it) otherwise compiles every
module from source in every process a test starts, 0.2-0.3 s of each `swarm` command's
start-up (a small `swarm up`: 1.5 s, 1.2 s with the bytecode). Python reads bytecode
whatever that variable says; it only stops Python writing it.

A shell starts a background job (``pytest &``, ``nohup pytest &``) with SIGINT ignored;
Python then installs no handler of its own, Ctrl-C raises no KeyboardInterrupt, and every
`swarm` process a test starts inherits the ignored SIGINT and would not stop when a test
interrupts it. Python's own handler, put back here, is reset to the default on exec, so
the processes the tests start get theirs too.
"""

from __future__ import annotations

import compileall
import signal
from pathlib import Path

if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
    signal.signal(signal.SIGINT, signal.default_int_handler)

ROOT = Path(__file__).resolve().parents[1]
for package in ("environment", "robot", "orchestrator"):
    compileall.compile_dir(ROOT / package, quiet=1)
