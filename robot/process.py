"""The whole life of one robot process: its Zenoh session, its node, its exit code.

``run_robot`` opens the session (a client of the environment's hub), runs
:class:`swarm.robot.node.RobotNode` until the run ends, and turns how it ended into
its exit code (and one line saying why). Ctrl-C and SIGTERM unwind it cleanly;
nothing is left open, but for an injected crash, which leaves as a real one would.

Exit codes: 0 the run ended normally (the environment said stop), 3 no Zenoh router
reachable, 4 refused by the environment, 5 no environment (a wrong run id, none within
the join timeout, gone longer than ``--give-up-s``, or a run that never started:
``abort``), 6 it cannot run the run's policy (or take the welcome's terms), 75 crashed
by the fault schedule to be restarted (its launcher starts it again), 130 interrupted.
"""

from __future__ import annotations

import os
import signal
import sys

from swarm.environment.bus import session as bus
from swarm.environment.security import pki
from swarm.robot.errors import Crashed, Refused
from swarm.robot.link import NoEnvironment
from swarm.robot.node import GIVE_UP_S, JOIN_TIMEOUT_S, RobotNode

EXIT_OK, EXIT_NO_BUS, EXIT_REFUSED, EXIT_NO_ENV, EXIT_INTERRUPTED = 0, 3, 4, 5, 130
EXIT_POLICY = 6  # it cannot run the run's policy (a plugin missing on its host, say)
CRASHED_TO_RESTART = 75  # an injected crash (K@T+D) its launcher restarts


class Stop(BaseException):
    """Raised by the signal handler to unwind the loop cleanly (a BaseException: no
    ``except Exception`` on the way, e.g. around a message decode, may swallow it)."""


def run_robot(
    connect: str,
    run_id: str,
    robot: int,
    lease_ms: int | None = None,
    tls: pki.TlsFiles | None = None,
    *,
    join_timeout_s: float = JOIN_TIMEOUT_S,
    give_up_s: float = GIVE_UP_S,
    restart: str = "keep",
    state_dir: str | None = None,
    restore: bool = False,
    policies: tuple[str, ...] = (),
    report=None,
) -> int:
    """The whole life of one robot process; returns its exit code (above: 0 a
    normal end of run, 3 no bus, 4 refused, 5 no environment, 6 it cannot run the policy,
    75 an injected crash its launcher restarts, 130 interrupted). ``tls``: its certificate,
    for a secure run; ``state_dir``: where it keeps its state for a crash restart, and
    ``restore``: it is that restart; ``policies``: the ``package.module:Name`` paths it may
    import if its welcome names one (swarm.robot.registry). ``report(robot, code, text)`` is
    told why it ended (default: one line on stderr)."""

    def on_signal(signum, _frame):
        raise Stop(signal.Signals(signum).name)

    def say(code: int, text: str) -> int:
        if report is not None:
            report(robot, code, text)
        elif text:
            print(f"robot {robot}: {text}", file=sys.stderr)
        return code

    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)
    session = None
    node = None
    try:
        bus.size_robot_runtime()  # before its session: one RX thread for its one link
        session = bus.open_session(
            bus.make_config("client", connect=[connect], lease_ms=lease_ms, tls=tls),
            timeout_s=min(join_timeout_s, 15.0),
        )
        bus.unlinger_sockets()  # its link's close() never blocks that thread (docs/lan.md)
        node = RobotNode(
            session, run_id, robot, connect=connect, join_timeout_s=join_timeout_s,
            give_up_s=give_up_s, restart=restart, state_dir=state_dir, restore=restore,
            policies=policies,
        )  # fmt: skip
        node.run()
        if node.refused is not None:  # said on stderr already
            return say(EXIT_POLICY, "")
        if node.aborted is not None:
            return say(EXIT_NO_ENV, f"the environment ended the run: {node.aborted}")
        return say(EXIT_OK, "")
    except Crashed:  # killed by the fault schedule, to come back: no goodbye, no cleanup
        os._exit(CRASHED_TO_RESTART)
    except Stop:
        return say(EXIT_INTERRUPTED, "")
    except Refused as err:
        return say(EXIT_REFUSED, f"the environment refused it: {err}")
    except NoEnvironment as err:
        return say(EXIT_NO_ENV, str(err))
    except bus.BusError as err:
        return say(EXIT_NO_BUS, str(err))
    finally:
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        signal.signal(signal.SIGTERM, signal.SIG_IGN)
        if node is not None:
            node.close()
        if session is not None:
            session.close()
