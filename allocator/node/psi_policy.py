"""Robust mode's choice of disturbance model per robot and step: fresh Psi, last Psi up to an age, or nominal."""

from __future__ import annotations

import logging

import numpy as np

log = logging.getLogger("mrta.allocator")


class PsiPolicy:
    """Robust mode: per robot, the learner's Psi, else its last one up to max_age, else nominal (None)."""

    def __init__(self, robust: bool, max_age: float, dt: float, lockstep: bool):
        self.robust, self.max_age, self.dt, self.lockstep = robust, max_age, dt, lockstep
        self.last: dict[str, tuple[np.ndarray, int, float]] = {}  # rid -> (vertices, step, monotonic time)
        self.mode: dict[str, str] = {}  # rid -> "fresh" | "last" | "nominal"
        self.counts = {"psi_last_used": 0, "psi_nominal": 0}

    def choose(self, k: int, now: float, ids, fresh: dict) -> list | None:
        """fresh: {rid: (p, n) array} of this step's learner output. One entry (array or None) per robot."""
        if not self.robust:
            return None
        out = []
        for rid in ids:
            if rid in fresh:
                self.last[rid] = (fresh[rid], k, now)
                out.append(fresh[rid])
                self._say(rid, "fresh", k)
                continue
            last = self.last.get(rid)
            age = None if last is None else ((k - last[1]) * self.dt if self.lockstep else now - last[2])
            if last is not None and age is not None and age <= self.max_age:  # age is None iff last is
                out.append(last[0])
                self.counts["psi_last_used"] += 1
                self._say(rid, "last", k, age)
            else:
                out.append(None)
                self.counts["psi_nominal"] += 1
                self._say(rid, "nominal", k, age)
        return out

    def forget(self, rid: str) -> None:
        self.last.pop(rid, None)
        self.mode.pop(rid, None)

    def _say(self, rid: str, mode: str, k: int, age: float | None = None) -> None:
        before = self.mode.get(rid)
        if before == mode:
            return
        self.mode[rid] = mode
        if mode == "fresh":
            if before is not None:
                log.info("step %d: %s: Psi from the learner again", k, rid)
        elif mode == "last":
            log.warning(
                "step %d: %s: no Psi from the learner: using its last Psi (for up to %.3g s)", k, rid, self.max_age
            )
        else:
            why = "no Psi yet" if age is None else f"last Psi {age:.3g} s old > {self.max_age:.3g} s"
            log.warning("step %d: %s: %s: nominal model (no disturbance term) until the learner answers", k, rid, why)
