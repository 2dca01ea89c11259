"""The real-time loop's health: shares of bad robot-steps over a sliding window, said once when they cross.

The allocator feeds it, step by step, what each robot's step was (`late`: stepped from a state the previous
step had used; `unjudged`: its progress not judged, sec. 6 of docs/method.md; `overrun`: the step ended past
its period); `crossings` returns the lines to say: one when a share first goes above its threshold over the
last `window` seconds ("r3: 12% of steps from a late state in the last 10 s"), one when it is back below
half of it, and nothing in between, however long it lasts. Times come from the caller's clock (tests step it).
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field

WINDOW_S = 10.0  # s: the window the shares are taken over
MIN_STEPS = 30  # robot-steps in the window before a share is judged (one second at 30 Hz)
# kind -> (threshold share, what the line says)
KINDS = {
    "late": (0.10, "of steps from a late state"),
    "unjudged": (0.20, "of steps not judged (the robot did not execute its command)"),
    "stopped": (0.05, "of periods stopped by its watchdog"),
    "overrun": (0.05, "of the allocator's steps past their period"),
}


@dataclass
class _Series:
    """(time, bad) marks of one robot and kind, the last WINDOW_S seconds."""

    marks: deque = field(default_factory=deque)
    bad: int = 0
    warned: bool = False

    def add(self, t: float, bad: bool, window: float) -> None:
        self.marks.append((t, bad))
        self.bad += bad
        while self.marks and self.marks[0][0] < t - window:
            self.bad -= self.marks.popleft()[1]

    def share(self) -> float:
        return self.bad / len(self.marks) if self.marks else 0.0


class LoopHealth:
    """Sliding shares of late, unjudged, stopped and overrun steps per robot ("team" for the allocator's own)."""

    def __init__(self, window: float = WINDOW_S, min_steps: int = MIN_STEPS, kinds: dict | None = None):
        self.window, self.min_steps = window, min_steps
        self.kinds = KINDS if kinds is None else kinds
        self.series: dict[tuple[str, str], _Series] = {}
        self.totals: dict[str, dict[str, int]] = {}  # kind -> robot -> bad steps over the whole run

    def add(self, t: float, kind: str, robot: str, bad: bool) -> None:
        """One robot-step (or, for "overrun", one allocator step with robot "team") at time t, s."""
        if kind not in self.kinds:
            raise ValueError(f"unknown health kind {kind!r}: one of {', '.join(self.kinds)}")
        s = self.series.get((kind, robot))
        if s is None:  # not setdefault: that would build a series per call (the allocator adds 2 a robot a step)
            s = self.series[(kind, robot)] = _Series()
        s.add(t, bool(bad), self.window)
        if bad:
            per = self.totals.setdefault(kind, {})
            per[robot] = per.get(robot, 0) + 1

    def crossings(self) -> list[str]:
        """The lines to say now: a share crossed above its threshold, or fell back below half of it."""
        out = []
        for (kind, robot), s in self.series.items():  # every step: sorted are only the lines said, if any
            if len(s.marks) < self.min_steps:
                continue
            threshold, what = self.kinds[kind]
            share = s.share()
            if not s.warned and share > threshold:
                s.warned = True
                out.append(((kind, robot), f"{robot}: {share:.0%} {what} in the last {self.window:g} s"))
            elif s.warned and share < threshold / 2:
                s.warned = False
                out.append(((kind, robot), f"{robot}: back to {share:.0%} {what} in the last {self.window:g} s"))
        return [line for _, line in sorted(out)]

    def summary(self) -> dict:
        """For summary.json: per kind, the bad steps of each robot over the run, and who is unhealthy now."""
        return {
            "window_s": self.window,
            "thresholds": {k: v[0] for k, v in self.kinds.items()},
            "totals": {k: dict(sorted(v.items())) for k, v in sorted(self.totals.items())},
            "warning_now": sorted(f"{robot}: {kind}" for (kind, robot), s in self.series.items() if s.warned),
        }
