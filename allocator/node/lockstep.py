"""The lock-step gate: step k waits for every member's state of step k (and the learner's Psi), resending late commands.

Composed into AllocatorNode (allocator/node/node.py) as its loop: it holds its own expectations and reads
the node's inbox and timeouts, and calls the node's `solve_and_publish` for each step.
"""

from __future__ import annotations

import logging
import time
from typing import TYPE_CHECKING

import numpy as np

from mrta.allocator.node.defaults import PSI_DEGRADED_WAIT, RESEND
from mrta.wire.process import Heartbeater

if TYPE_CHECKING:
    from mrta.allocator.node.node import AllocatorNode

log = logging.getLogger("mrta.allocator")


class LockstepLoop:
    """Step k when every member's state of step k is in (and the learner's Psi, robust mode), or its timeout."""

    def __init__(self, node: AllocatorNode):
        self.node = node
        # rid -> (join time of the member, step of the state we wait for, None: its newest)
        self.expect: dict[str, tuple] = {}
        self.psi_degraded = False  # the learner missed a step's Psi: wait only PSI_DEGRADED_WAIT until it answers

    def _acceptable(self, rid: str):
        """The member's state usable now: the one of the step we expect, or (new, left out) its newest."""
        got = self.node.inbox.state_since_join(rid)
        if got is None:
            return None
        want = self.expect.get(rid)
        if want is None or want[0] != self.node.inbox.members.get(rid):  # a new member, or a new life of it
            return got[0]
        return got[0] if want[1] is None or got[0].step == want[1] else None

    def gather_lockstep(self, k: int, beats: Heartbeater | None = None):
        """Block until step k can be solved: (ids, states {rid: RobotState}, psis {rid: array}) or None (stop)."""
        ib = self.node.inbox
        t_begin = time.monotonic()
        psi_from = None
        next_resend = t_begin + RESEND
        said_empty = False
        left_out: set = set()
        while not self.node.stop.is_set():
            resend = []
            with ib.cond:
                now = time.monotonic()
                ids = [r for r in ib.member_ids() if r not in self.node.removed]
                for gone in [r for r in self.expect if r not in ib.members]:
                    del self.expect[gone]
                    self.node.psi_policy.forget(gone)
                if not ids:
                    if not said_empty:
                        said_empty = True
                        log.warning("step %d: no robots: waiting", k)
                    ib.cond.wait(0.1)
                    t_begin = time.monotonic()
                    continue
                have = {r: st for r in ids if (st := self._acceptable(r)) is not None}
                missing = [r for r in ids if r not in have and r not in left_out]
                if missing and now - t_begin < self.node.state_timeout:
                    if now >= next_resend:
                        resend = [r for r in missing if r in self.node.last_cmd and self.expect.get(r, (0, -1))[1] == k]
                        next_resend = now + RESEND
                    else:
                        ib.cond.wait(min(0.1, next_resend - now))
                else:
                    for r in missing:
                        log.warning(
                            "step %d: no state from %s within %.3g s: left out of this step",
                            k,
                            r,
                            self.node.state_timeout,
                        )
                        self.node.events["state_timeouts"] += 1
                        self.expect[r] = (ib.members[r], None)  # from now on: its newest state, any step
                        left_out.add(r)
                    if missing:
                        continue  # a left-out robot's newest state may be usable at once
                    if not have:
                        t_begin, left_out = now, set()
                        ib.cond.wait(0.1)
                        continue
                    psis, psi_from = self._psis(k, have, now, psi_from)
                    if psis is None:
                        continue
                    return [r for r in ids if r in have], have, psis
            self._resend(resend)  # outside the lock: a blocking put must not stall the callbacks
            if beats:
                beats.beat()
        return None

    def _psis(self, k: int, have: dict, now: float, psi_from: float | None) -> tuple[dict | None, float | None]:
        """(the learner's Psi for the states in `have`, when the Psi wait began): None while they are still
        awaited (after a wait of at most 0.1 s, inbox.cond held), the ones there after the Psi timeout."""
        ib = self.node.inbox
        psis: dict = {}
        if self.node.mode == "robust":
            for r, st in have.items():
                p = ib.psi_for(r, st)
                if p is not None:
                    psis[r] = np.array(p.vertices, dtype=float)
            # the learner models the scenario's robots: one that joined beyond them is planned without Psi
            if ib.learners and any(r not in psis and r in self.node.scenario_ids for r in have):
                psi_from = now if psi_from is None else psi_from
                limit = PSI_DEGRADED_WAIT if self.psi_degraded else self.node.psi_timeout
                if now - psi_from < limit:
                    ib.cond.wait(min(0.1, limit - (now - psi_from)))
                    return None, psi_from
                if not self.psi_degraded:
                    log.warning(
                        "step %d: no Psi from the learner within %.3g s for %s",
                        k,
                        self.node.psi_timeout,
                        ", ".join(r for r in have if r not in psis),
                    )
                    self.psi_degraded = True
                self.node.events["psi_timeouts"] += 1
            elif self.psi_degraded and psis:
                self.psi_degraded = False
                log.info("step %d: the learner answers again", k)
        return psis, psi_from

    def _resend(self, resend: list) -> None:
        """The last command again to each robot whose state of its step is late (a fresh seq: it answers its
        newest state of that step; one that moved meanwhile ignores it)."""
        for r in resend:
            step, u = self.node.last_cmd[r]
            got = self.node.inbox.states.get(r)
            if got is None or got[0].step != step:
                continue
            self.node.send(r, step, u, got[0].seq)  # answers its newest state of that step: fresh
            self.node.events["command_resends"] += 1

    def run(self, beats: Heartbeater | None = None) -> None:
        while self.node.k < self.node.n_steps and not self.node.stop.is_set():
            t0 = time.perf_counter()
            self.node.apply_events(self.node.k * self.node.dt)
            got = self.gather_lockstep(self.node.k, beats)
            if got is None:
                break
            ids, states, fresh = got
            self.node.stats.add_time("wait", time.perf_counter() - t0)
            self.node.monitor_previous(ids, states)
            used = [(states[r].seq, states[r].t, self.node.inbox.states.get(r, (None, float("nan")))[1]) for r in ids]
            self.node.solve_and_publish(
                self.node.k,
                self.node.k * self.node.dt,
                ids,
                [np.array(states[r].x) for r in ids],
                fresh,
                used,
                charges=[states[r].charge for r in ids],
            )
            with self.node.inbox.cond:
                for r in ids:
                    self.expect[r] = (self.node.inbox.members.get(r), self.node.k + 1)
            self.node.k += 1
            if beats:
                beats.beat()
        if self.node.k >= self.node.n_steps and self.node.prev is not None:
            # the embedded run's monitor also sees the states after the last step
            got = self._final_states()
            if got:
                self.node.monitor_previous(list(got), got)

    def _final_states(self) -> dict:
        deadline = time.monotonic() + min(self.node.state_timeout, 2.0)
        prev = self.node.prev
        assert prev is not None  # the caller's condition
        ids = prev[0]
        with self.node.inbox.cond:
            while not self.node.stop.is_set():
                have = {
                    r: st
                    for r in ids
                    if (st := self._acceptable(r)) is not None and self.expect.get(r, (0, -1))[1] == self.node.k
                }
                if len(have) == len(ids) or time.monotonic() >= deadline:
                    return have
                self.node.inbox.cond.wait(0.05)
        return {}
