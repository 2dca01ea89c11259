"""Robots beyond the scenario list joining an open team (docs/missions.md sec. 4), the allocator's side.

A robot the scenario does not name is admitted on its first valid `robot_info` (its kind and limits, each within
the kind's plausible range: mrta.wire.RobotInfo), at most MAX_GUESTS of them per run and JOIN_RATE admissions a
second (a flood of new ids is dropped before it is decoded, counted `over_budget`). Its liveliness tokens that came
before are kept (a few per id, for a bounded number of ids) and count from its admission; its first state is checked
like any robot's (inside the arena, plausible), so its start pose is what it announces there. From then on it is a
member like the scenario's robots (TeamInbox), allocated from the next step, out when its token goes.
"""

from __future__ import annotations

import logging
from typing import Any

from mrta.config.guests import JOIN_BURST, JOIN_RATE, MAX_GUESTS
from mrta.sim.kinds import make_model
from mrta.wire import OVER_BUDGET, DropCounter, RobotInfo
from mrta.wire.bounds import Budget

log = logging.getLogger("mrta.allocator")

PENDING_IDS, PENDING_LIVES = 2 * MAX_GUESTS, 4  # tokens kept before an admission: ids, and instances per id


class Guests:
    """The admissions of one open team's allocator (its inbox's callbacks call it; it holds no lock of its own)."""

    def __init__(self, inbox: Any, drops: DropCounter):  # its TeamInbox (which imports this module)
        self.inbox, self.drops = inbox, drops
        self.budget = Budget(JOIN_RATE, JOIN_BURST)
        self.pending: dict[str, dict[str, float]] = {}  # id -> {instance: time} of tokens before its admission
        self.admitted: dict[str, str] = {}  # id -> kind, in order of admission

    def token(self, rid: str, instance: str, gone: bool) -> None:
        """A liveliness token (or its DELETE) of a robot not admitted yet: kept for its admission (hold inbox.cond)."""
        lives = self.pending.get(rid)
        if gone:
            if lives is not None:
                lives.pop(instance, None)
                if not lives:
                    del self.pending[rid]
            return
        if (lives is None and len(self.pending) >= PENDING_IDS) or (lives is not None and len(lives) >= PENDING_LIVES):
            self.drops.drop("alive", OVER_BUDGET, f"{rid}: tokens of robots not admitted")
            return
        self.pending.setdefault(rid, {})[instance] = self.inbox.clock()

    def on_info(self, sample, rid: str) -> None:
        """robot_info on the key of robot `rid`, not a member of the team yet: admit it if it is valid and bounded."""
        if len(self.admitted) >= MAX_GUESTS:
            self.drops.drop("info", OVER_BUDGET, f"{rid}: {MAX_GUESTS} robots beyond the scenario's joined already")
            return
        if not self.budget.allow("join", self.inbox.clock()):
            self.drops.drop("info", OVER_BUDGET, f"{rid}: joins beyond {JOIN_RATE:g}/s")
            return
        msg = self.drops.decode_sample(sample, RobotInfo, topic="info")  # kind and limits bounded by RobotInfo
        if not isinstance(msg, RobotInfo):
            return
        model = make_model(msg.kind, dict(zip(msg.params, msg.values)))
        with self.inbox.cond:
            if msg.robot in self.inbox.kind:  # admitted meanwhile (another thread's copy)
                return
            self.admitted[msg.robot] = msg.kind
            self.inbox.admit(msg.robot, msg.kind, model, self.pending.pop(msg.robot, {}))
        self.inbox.logs.log(
            logging.INFO,
            f"guest {msg.robot}",
            "robot %s (%s, not in the scenario) admitted: %s",
            msg.robot,
            msg.kind,
            model,
        )
