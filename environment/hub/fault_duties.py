"""The environment's fault duties, tick by tick: crashes, restarts, and what each link loses.

Mixed into :class:`swarm.environment.hub.node.EnvironmentNode`, whose state it uses (the
membership, the journal, the counters, the open tick's tally). The schedule's
draws are :mod:`swarm.environment.model.injection`'s, the simulator's too, so a lockstep run
with faults is the simulated one: a robot cut off or whose observation is lost is
sent nothing that tick; a choice lost on its way counts for nothing; the robots a
crash ``K@T+D`` killed are admitted again at tick T + D (in lockstep the tick
waits for them), fresh or with the state they kept.
"""

from __future__ import annotations

import time

import numpy as np

from swarm.environment.bus import session as bus
from swarm.environment.model.faults import crash_victims
from swarm.environment.model.feedback import NONE
from swarm.environment.wire import protocol as wire

RESTART_WAIT_S = 0.005


class FaultDuties:
    def _crash_and_restart(self, tick: int) -> None:
        """At the start of ``tick``: the restarts due, then the crashes (among the living)."""
        crashes = self.injection.model.crashes
        for index, crash in enumerate(crashes):
            if crash.restart_tick == tick:
                self._restart(tick, self.crashed.pop(index, []))
        for index, crash in enumerate(crashes):
            if crash.tick != tick:
                continue
            alive = list(self.membership.members)
            victims = crash_victims(self.seed, tick, crash.count, alive)
            back = crash.restart_after or 0
            for robot in victims:
                self._send(robot, "kill", wire.Kill(robot, tick, back))
                self.membership.kill(robot, returning=back > 0)
                self._remove(robot)
                self.counters.count("crashes", robot)
                self._fault("crash", robot, injected=True, restart_tick=crash.restart_tick)
            if back:
                self.crashed[index] = victims

    def _restart(self, tick: int, robots: list[int]) -> None:
        """Admit the new processes of ``robots`` again; in lockstep, wait for them to say hello
        (up to the join timeout), so the tick is the one the simulator steps."""
        deadline = time.monotonic() + self.emu.join_timeout_s
        for robot in robots:
            waiting = self.membership.revive(robot)
            if waiting is not None:
                self._welcome_back(robot, *waiting)
        while self.emu.lockstep and not all(r in self.membership for r in robots):
            if time.monotonic() > deadline:
                missing = sorted(r for r in robots if r not in self.membership)
                raise TimeoutError(
                    f"robots {missing} did not come back from their crash at tick {tick} "
                    f"within {self.emu.join_timeout_s:g} s: is their launcher still running?"
                )
            for sample in self.inbox.take_queued([]):
                self._handle(sample)
            self._poll_liveliness()
            time.sleep(RESTART_WAIT_S)

    def _welcome_back(self, robot: int, nonce: int, info: dict) -> None:
        self.membership.members[robot]["admitted_tick"] = self.tick  # a member from now on
        self.counters.count("restarts", robot)
        restart = self.injection.model.restart
        self._fault("restart", robot, restart=restart, pid=info.get("pid"), host=info.get("host"))
        self._send(robot, "welcome", wire.Welcome(robot, self.tick, nonce, self._robot_config()))

    def _observe_all(self, tick: int, ids: np.ndarray, stimulus: np.ndarray) -> set[int]:
        """Send each member the observation of tick - obs_lag (with the feedback it carried
        then) unless it is cut off or the message is lost; returns the robots sent one (in
        lockstep, those the tick waits for). ``stimulus``: this tick's, of every robot."""
        cut, lost = self.injection.open(tick)
        for what, index, robots in self.injection.partition_news(tick):
            self._fault(f"partition_{what}", None, partition=index, robots=robots)
        seen = tick - self.timing.obs_lag
        sent = set()
        members, rows, feedback = ids.tolist(), stimulus.tolist(), self.feedback
        self.sent.put_many(tick, ((r, rows[r], feedback.get(r, NONE)) for r in members))
        cut, lost = cut.tolist(), lost.tolist()  # (numpy scalars cost more to read one by one)
        for robot in members:
            then = self.sent.get(seen, robot) if seen >= 0 else None
            if then is None:  # nothing to see yet (the first ticks of a lag), or not a member then
                continue
            row, fb = then
            member = self.membership.members[robot]
            if fb[0] < member.get("admitted_tick", member["joined_tick"]):
                fb = NONE  # feedback of a tick before this process joined: not its own
            if cut[robot]:
                continue
            if lost[robot]:
                self.counters.count("lost_obs", robot)
                self._fault("loss", robot, message="obs", decided_tick=tick)
                continue
            pub = self.obs_pubs.get(robot)
            if pub is None:
                pub = self.obs_pubs[robot] = bus.declare_hub_publisher(
                    self.session, wire.to_robot_key(self.run_id, robot, "obs")
                )
            payload = wire.Obs.pack(seen, robot, row, fb)
            pub.put(payload)
            self.counters.obs_sent += 1
            if self.injection.duplicate_obs(robot, tick):
                pub.put(payload)
                self.counters.count("duplicates", robot)
                self._fault("duplicate", robot, message="obs", decided_tick=tick)
            sent.add(robot)
        return sent

    def _choice_lost(self, robot: int, msg: wire.Choice) -> bool:
        """A choice that arrived but was lost on its way (or sent while cut off): logged and
        counted as lost, and the tick no longer waits for it."""
        sent_at = msg.tick + self.timing.obs_lag  # it answered the observation sent then
        if not (self.injection.choice_lost(robot, sent_at) or self.injection.cut[robot]):
            return False
        if msg.tick == self.tick - self.timing.obs_lag:  # its answer to this tick's obs
            self.commits.expected.discard(robot)  # (not a late copy of an older one)
        if (robot, msg.tick) in self.lost_choices:  # its injected duplicate: lost as well
            return True
        self.lost_choices.add((robot, msg.tick))
        self.counters.count("lost_choices", robot)
        self._fault("loss", robot, message="choice", decided_tick=msg.tick)
        self._log_decision(robot, msg.tick, msg.task, msg.state, in_time=False, lost=True)
        return True
