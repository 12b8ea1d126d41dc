"""The environment's side of membership on the bus: tokens, hellos, leaves and rejoins.

A mixin of :class:`swarm.environment.hub.node.EnvironmentNode` (it uses the node's
session, membership, intake, journal and tick); every rule it applies is in the
pure :mod:`swarm.environment.hub.membership`. Kept apart so the node stays one tick's
worth of code.

- A token that goes while its robot is a member: the robot *leaves* (logged).
- A hello: admitted (a *join*, a *rejoin* if it says so), welcomed again (the
  member itself), or refused with the reason, which the robot prints and exits on
  (an id outside the run or taken, a crashed id, another swarm version).
- A robot that left and is heard from again (its token is back, or a message
  from its last admitted process arrives) is asked to rejoin (``control``
  ``rejoin``, at most once a second): it says hello again and counts from the
  next tick.
"""

from __future__ import annotations

import time

from swarm.environment.bus import session as bus
from swarm.environment.hub import checkpoint
from swarm.environment.hub.membership import AGAIN, JOINED, version_mismatch
from swarm.environment.wire import protocol as wire

REFUSED = ("id_taken", "killed", "unknown_id", "bad_version")  # the process is told why


class Admission:
    def _poll_liveliness(self) -> None:
        for robot, alive in self.tokens.poll():
            self.membership.token(robot, alive)
            if not alive and robot in self.membership:
                self._remove(robot, "liveliness token gone")
                self.counters.count("leaves", robot)
                self._fault("leave", robot, reason="liveliness token gone")
            elif alive:
                held = self.membership.held(robot)  # a hello that came before its token
                if held is not None:
                    self._hello(robot, held)
                else:
                    self._invite(robot, "your liveliness token is back")
        self.membership.check_refusals()  # a robot that said it cannot run the policy, and left

    def _unlinger(self) -> None:
        """Linger off on the links of the robots that joined since the last call: once for a
        batch of joins (it visits every socket of the process: 30 joins at once, one call
        rather than 30 took a standing swarm's hand-over from 140 to 50 ms)."""
        if self.unlinger_due:
            self.unlinger_due = False
            bus.unlinger_sockets()

    def _remove(self, robot: int, reason: str = "left") -> None:
        self.membership.remove(robot, self.tick, reason)
        self.feedback.pop(robot, None)
        self.commits.forget(robot)

    def _invite(self, robot: int, why: str) -> None:
        """Ask a robot that left, and is heard from again, to say hello again."""
        if self.membership.invite(robot, time.monotonic()):
            self._send(robot, "control", wire.Control(robot, "rejoin", why))

    def _hello(self, robot: int, msg: wire.Hello) -> None:
        info = {"pid": msg.pid, "host": msg.host, "version": msg.version}
        info |= {"address": msg.address}
        if msg.rejoin:
            info |= {"rejoin": True, "restart": msg.restart}
        outcome, reason = self._admit(robot, msg.nonce, info)
        if outcome == JOINED and robot in self.membership.revived:  # back from its crash
            self.membership.revived.discard(robot)
            self._welcome_back(robot, msg.nonce, info)
            return
        if outcome == JOINED:
            self.counters.count("joins", robot)
            self._fault("join", robot, **info)
            self.unlinger_due = True  # its link is open by now: never let its close() block
        if outcome in (JOINED, AGAIN):
            config = self._robot_config()
            restore = checkpoint.restore_for(self, robot)
            if restore is not None and not (msg.rejoin and msg.restart == "fresh"):
                config["restore"] = restore  # after a resume: carry on from its last counted choice
            welcome = wire.Welcome(robot, self.tick, msg.nonce, config)
            self._send(robot, "welcome", welcome)
            return
        if outcome == "not_yet":  # a crashed robot's new process, early: it waits its turn
            return
        if outcome == "no_token":  # its token may be on its way: admitted when it comes
            self.membership.hold(robot, msg, time.monotonic())
            return
        self.intake.reject(robot, "hello", outcome, reason, self.tick, time.monotonic())
        if outcome in REFUSED:  # tell that process why: it leaves
            self._send(robot, "refuse", wire.Refuse(robot, msg.nonce, reason))

    def _admit(self, robot: int, nonce: int, info: dict) -> tuple[str, str | None]:
        # after a resume, a checkpoint's member is the same robot: its feedback is its own
        own = -1 if self.resumed and robot in self.waiting_for else self.tick
        info = {**info, "joined_tick": self.tick + 1, "admitted_tick": own}
        return self.membership.admit(robot, nonce, info)

    def _not_back(self, missing: list[int]) -> None:
        """After a resume: the checkpoint's members that did not come back in time leave."""
        for robot in missing:
            reason = "did not come back after the resume"
            self.membership.timeline.setdefault(robot, []).append(
                {"event": "leave", "tick": self.tick, "reason": reason}
            )
            self.counters.count("leaves", robot)
            self._fault("leave", robot, reason=reason)

    def _other_version(self, robot: int, peek: dict) -> None:
        """A hello of another wire version: refuse it, naming both versions."""
        ours = (wire.VERSION, peek["v"])
        reason = version_mismatch(self.membership.version, peek["version"], ours)
        self._send(robot, "refuse", wire.Refuse(robot, peek["nonce"], reason))

    def _robot_config(self) -> dict:
        return {**self.config, "injection": self.emu.injection()}
