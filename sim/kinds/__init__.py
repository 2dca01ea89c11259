"""The robot kinds: `ROBOT_KINDS` maps a kind's name to its model class.

A new kind is one module here (a frozen dataclass implementing
`sim.kinds.base.RobotModel`, with its class-level declarations) plus one line
below; the world, the learner, the wire, the scenario parser, plots and the
Rerun view all read the registry.
"""
from __future__ import annotations

from sim.kinds.base import KindStyle, RobotModel, heading, nominal_step, wrap_angle, wrap_heading
from sim.kinds.single_integrator import SingleIntegrator
from sim.kinds.unicycle import Unicycle

ROBOT_KINDS: dict[str, type] = {cls.kind: cls for cls in (Unicycle, SingleIntegrator)}


def ground_kinds() -> tuple:
    """The kinds that drive on the ground (`on_ground`): what a disturbance region acts on by default."""
    return tuple(name for name, cls in ROBOT_KINDS.items() if cls.on_ground)


def robot_kind(name: str) -> type:
    """The model class of kind `name`; ValueError naming the known kinds otherwise."""
    try:
        return ROBOT_KINDS[name]
    except (KeyError, TypeError):
        raise ValueError(f"unknown robot kind {name!r}; expected one of {', '.join(sorted(ROBOT_KINDS))}") from None


__all__ = ["ROBOT_KINDS", "KindStyle", "RobotModel", "SingleIntegrator", "Unicycle", "ground_kinds", "heading", "nominal_step",
           "robot_kind", "wrap_angle", "wrap_heading"]
