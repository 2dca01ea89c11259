"""The true dynamics of one robot, in plain floats: the arena, the disturbance regions, saturation, the Euler step.

The paper's input disturbance u_d = u + a cos(theta) [1, 0]^T inside rectangular
regions (sec. V), acting only on the robot kinds a region names. `true_step` is the
one home of a robot's physics: mrta.sim.world.World steps every robot of an embedded run
with it and mrta.agents.body.SimBody steps an agent's simulated robot with it, so a
lock-step team of agents moves bit for bit like the embedded run. No numpy: an agent
process imports this and stays lean (issue 12); Python floats, math.cos/sin and the
robot kinds' float methods (mrta.sim.kinds.base.RobotModel) only.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, NamedTuple

if TYPE_CHECKING:  # numpy for the annotations only: an agent never imports it
    import numpy

from mrta.sim.kinds import RobotModel, ground_kinds, heading, wrap_heading
from mrta.sim.robotarium import ARENA_X_MAX, ARENA_X_MIN, ARENA_Y_MAX, ARENA_Y_MIN


@dataclass(frozen=True)
class Arena:
    """Axis-aligned workspace; Robotarium bounds by default."""

    x_min: float = ARENA_X_MIN  # m
    x_max: float = ARENA_X_MAX  # m
    y_min: float = ARENA_Y_MIN  # m
    y_max: float = ARENA_Y_MAX  # m

    def describe(self) -> str:
        """'[-1.6, 1.6] x [-1, 1]' (m), for messages."""
        return f"[{self.x_min:g}, {self.x_max:g}] x [{self.y_min:g}, {self.y_max:g}]"

    def contains(self, p: Sequence[float] | numpy.ndarray, margin: float = 0.0) -> bool:
        """Is the point p inside the arena shrunk by `margin` on every side (closed set)?"""
        x, y = float(p[0]), float(p[1])
        return self.x_min + margin <= x <= self.x_max - margin and self.y_min + margin <= y <= self.y_max - margin


@dataclass(frozen=True)
class DisturbanceRegion:
    """Rectangle where robots of the kinds in `affects` (default: those on the ground) get u_d = u + a cos(theta) [1, 0]^T."""

    x_min: float
    x_max: float
    y_min: float
    y_max: float
    a: float
    affects: tuple[str, ...] = field(default_factory=ground_kinds)

    def contains(self, p: Sequence[float]) -> bool:
        return self.x_min <= p[0] <= self.x_max and self.y_min <= p[1] <= self.y_max

    def acts_on(self, model: RobotModel, x: Sequence[float]) -> bool:
        # Membership is decided on the output point p, the point the CBFs steer.
        return model.kind in self.affects and self.contains(model.point(x))


def disturbance_bound(regions: Sequence[DisturbanceRegion], kind: str) -> float:
    """The largest speed (m/s) the regions can add to a robot of `kind`: sum of |a| of those affecting it.

    |a cos(theta) [1, 0]^T| <= |a| on the input, so on the state's position and the output point too.
    """
    return float(sum(abs(r.a) for r in regions if kind in r.affects))


def disturbed_input(
    model: RobotModel, x: Sequence[float], u: Sequence[float], regions: Sequence[DisturbanceRegion]
) -> tuple[float, float]:
    """The input the physics sees. Overlapping regions add up (superposed slopes)."""
    u0, u1 = float(u[0]), float(u[1])
    for region in regions:
        if region.acts_on(model, x):
            u0 += region.a * math.cos(heading(model, x))
    return (u0, u1)


def saturate(model: RobotModel, u: Sequence[float]) -> tuple[float, float]:
    """u clipped to the model's box |u_k| <= u_max_k (as numpy.clip: max, then min)."""
    hi0, hi1 = model.input_limits
    return (min(max(float(u[0]), -hi0), hi0), min(max(float(u[1]), -hi1), hi1))


class TrueStep(NamedTuple):
    x: tuple[float, ...]  # x[k+1], heading wrapped
    xdot: tuple[float, ...]  # measured (x[k+1] - x[k]) / dt, the heading difference wrapped (the true turn)
    u: tuple[float, float]  # the saturated command: what the robot applied (the learner's u)
    u_d: tuple[float, float]  # what the physics saw (ground truth, for tests and plots)


def true_step(
    model: RobotModel, x: Sequence[float], u_cmd: Sequence[float], dt: float, regions: Sequence[DisturbanceRegion]
) -> TrueStep:
    """One Euler step of the true dynamics of one robot.

    The command is saturated first: the disturbance is physics (a slope), not
    part of the command, so u_d may exceed u_max.
    """
    u = saturate(model, u_cmd)
    u_d = disturbed_input(model, x, u, regions)
    x_next = tuple(wrap_heading(model, list(model.moved(x, u_d, dt))))
    d = wrap_heading(model, [a - b for a, b in zip(x_next, x)])  # heading crossed +-pi: the true turn
    return TrueStep(x_next, tuple(v / dt for v in d), u, u_d)
