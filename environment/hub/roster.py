"""Who is in the run, on the bus: tokens, hellos, welcomes, refusals, leaves, rejoins and
the returns of crashed robots.

Every rule is the pure :mod:`swarm.environment.hub.membership`'s; the roster applies
them, answers on the bus (through the outbox) and logs them (through the journal). It
returns what changed, the robots that left, for the tick loop to settle in the run's
books, and never reaches into them.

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
from collections.abc import Callable

from swarm.environment.bus import session as bus
from swarm.environment.bus.liveliness import NEWS_MAX, Tokens
from swarm.environment.hub.counters import Counters
from swarm.environment.hub.intake import Intake
from swarm.environment.hub.journal import Journal
from swarm.environment.hub.membership import AGAIN, JOINED, Membership, version_mismatch
from swarm.environment.hub.outbox import Outbox
from swarm.environment.wire import protocol as wire

REFUSED = ("id_taken", "killed", "unknown_id", "bad_version")  # the process is told why


class Roster:
    def __init__(
        self,
        membership: Membership,
        tokens: Tokens,
        intake: Intake,
        counters: Counters,
        journal: Journal,
        outbox: Outbox,
        terms: Callable[[], dict],
        restart: str,
    ) -> None:
        self.membership, self.tokens, self.intake = membership, tokens, intake
        self.counters, self.journal, self.outbox = counters, journal, outbox
        self.terms = terms  # the run's terms, as a welcome carries them
        self.restart = restart  # how crashed robots come back: "fresh" or "keep"
        self.unlinger_due = False  # robots joined whose links still linger (unlinger)
        self.waiting_for: list[int] = list(range(membership.capacity))  # before the first tick
        # after a resume, until the first tick: each checkpoint member's acknowledged state
        self.restores: dict[int, dict] | None = None

    def poll(self, tick: int) -> list[int]:
        """Take the liveliness news; returns the members that left."""
        left = []
        news = self.tokens.poll()
        if self.tokens.dropped:  # a flood of tokens: counted and logged, never queued
            why = f"{self.tokens.dropped} liveliness news items past {NEWS_MAX} waiting"
            self.intake.reject(None, "token", "flood", why, tick, time.monotonic())
        for robot, alive in news:
            self.membership.token(robot, alive)
            if not alive and robot in self.membership:
                self.membership.remove(robot, tick, "liveliness token gone")
                self.counters.count("leaves", robot)
                self.journal.fault(tick, "leave", robot, {"reason": "liveliness token gone"})
                left.append(robot)
            elif alive:
                held = self.membership.held(robot)  # a hello that came before its token
                if held is not None:
                    self.hello(robot, held, tick)
                else:
                    self.invite(robot, "your liveliness token is back")
        self.membership.check_refusals()  # a robot that said it cannot run the policy, and left
        return left

    def unlinger(self) -> None:
        """Linger off on the links of the robots that joined since the last call: once for a
        batch of joins (it visits every socket of the process: 30 joins at once, one call
        rather than 30 took a standing swarm's hand-over from 140 to 50 ms)."""
        if self.unlinger_due:
            self.unlinger_due = False
            bus.unlinger_sockets()

    def invite(self, robot: int, why: str) -> None:
        """Ask a robot that left, and is heard from again, to say hello again."""
        if self.membership.invite(robot, time.monotonic()):
            self.outbox.send(robot, "control", wire.Control(robot, "rejoin", why))

    def hello(self, robot: int, msg: wire.Hello, tick: int) -> None:
        info = {"pid": msg.pid, "host": msg.host, "version": msg.version}
        info |= {"address": msg.address}
        if msg.rejoin:
            info |= {"rejoin": True, "restart": msg.restart}
        # after a resume, a checkpoint's member is the same robot: its feedback is its own
        own = -1 if self.restores is not None and robot in self.waiting_for else tick
        outcome, reason = self.membership.admit(
            robot, msg.nonce, {**info, "joined_tick": tick + 1, "admitted_tick": own}
        )
        if outcome == JOINED and robot in self.membership.revived:  # back from its crash
            self.membership.revived.discard(robot)
            self.welcome_back(robot, msg.nonce, info, tick)
            return
        if outcome == JOINED:
            self.counters.count("joins", robot)
            self.journal.fault(tick, "join", robot, info)
            self.unlinger_due = True  # its link is open by now: never let its close() block
        if outcome in (JOINED, AGAIN):
            terms = self.terms()
            restore = None if self.restores is None else self.restores.get(robot)
            if restore is not None and not (msg.rejoin and msg.restart == "fresh"):
                terms["restore"] = restore  # after a resume: carry on from its last counted choice
            self.outbox.send(robot, "welcome", wire.Welcome(robot, tick, msg.nonce, terms))
            return
        if outcome == "not_yet":  # a crashed robot's new process, early: it waits its turn
            return
        if outcome == "no_token":  # its token may be on its way: admitted when it comes
            self.membership.hold(robot, msg, time.monotonic())
            return
        now = time.monotonic()
        self.intake.reject(robot, "hello", outcome, reason, tick, now)
        if outcome in REFUSED and self.intake.budget.refusal(robot, now):  # a few a second
            self.outbox.send(robot, "refuse", wire.Refuse(robot, msg.nonce, reason))  # it leaves

    def welcome_back(self, robot: int, nonce: int, info: dict, tick: int) -> None:
        """A crashed robot's new process, admitted when the schedule brings it back."""
        self.membership.readmit(robot, tick)  # a member, with feedback of its own, from now on
        self.counters.count("restarts", robot)
        detail = {"restart": self.restart, "pid": info.get("pid"), "host": info.get("host")}
        self.journal.fault(tick, "restart", robot, detail)
        self.outbox.send(robot, "welcome", wire.Welcome(robot, tick, nonce, self.terms()))

    def started(self) -> None:
        """The first tick: from now on every robot that joins is new to the run."""
        self.restores = None

    def resume(self, members: list[int], restores: dict[int, dict]) -> None:
        """A resumed run waits for the checkpoint's ``members`` and gives each its state."""
        self.waiting_for, self.restores = members, restores

    def not_back(self, missing: list[int], tick: int) -> None:
        """After a resume: the checkpoint's members that did not come back in time leave."""
        reason = "did not come back after the resume"
        for robot in missing:
            self.membership.never_back(robot, tick, reason)
            self.counters.count("leaves", robot)
            self.journal.fault(tick, "leave", robot, {"reason": reason})

    def other_version(self, robot: int, peek: dict) -> None:
        """A hello of another wire version: refuse it, naming both versions."""
        if not self.intake.budget.refusal(robot, time.monotonic()):
            return  # a few a second
        ours = (wire.VERSION, peek["v"])
        reason = version_mismatch(self.membership.version, peek["version"], ours)
        self.outbox.send(robot, "refuse", wire.Refuse(robot, peek["nonce"], reason))

    def report(self, robot: int, msg: wire.Report, tick: int) -> None:
        if msg.fault == "policy":  # the robot cannot run the run's policy, and leaves
            error = self.membership.refuse(robot, msg.detail)
            self.journal.fault(tick, "policy", robot, {"error": error})
