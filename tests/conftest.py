"""For the whole suite: it behaves the same however it was started.

A shell starts a background job (``pytest &``, ``nohup pytest &``) with SIGINT ignored;
Python then installs no handler of its own, Ctrl-C raises no KeyboardInterrupt, and every
`swarm` process a test starts inherits the ignored SIGINT and would not stop when a test
interrupts it. Python's own handler, put back here, is reset to the default on exec, so
the processes the tests start get theirs too.
"""

from __future__ import annotations

import signal

if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
    signal.signal(signal.SIGINT, signal.default_int_handler)
