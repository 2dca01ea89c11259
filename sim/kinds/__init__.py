"""The robot kinds: `ROBOT_KINDS` maps a kind's name to its model class.

A new kind is one module here (a frozen dataclass implementing
`mrta.sim.kinds.base.RobotModel`, with its class-level declarations) plus one line
below; the world, the learner, the wire, the scenario parser, plots and the
Rerun view all read the registry.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from mrta.sim.kinds.base import KindStyle, RobotModel, heading, nominal_step, wrap_angle, wrap_heading
from mrta.sim.kinds.single_integrator import SingleIntegrator
from mrta.sim.kinds.unicycle import Unicycle

ROBOT_KINDS: dict[str, type[RobotModel]] = {cls.kind: cls for cls in (Unicycle, SingleIntegrator)}


def ground_kinds() -> tuple[str, ...]:
    """The kinds that drive on the ground (`on_ground`): what a disturbance region acts on by default."""
    return tuple(name for name, cls in ROBOT_KINDS.items() if cls.on_ground)


def robot_kind(name: str) -> type[RobotModel]:
    """The model class of kind `name`; ValueError naming the known kinds otherwise."""
    try:
        return ROBOT_KINDS[name]
    except (KeyError, TypeError):
        raise ValueError(f"unknown robot kind {name!r}; expected one of {', '.join(sorted(ROBOT_KINDS))}") from None


def model_params(model: RobotModel) -> dict[str, float]:
    """The parameters a model declares (its dataclass fields: limits and geometry), e.g. {"l_p": 0.05, "v_max": 0.2, ...}."""
    import dataclasses

    fields = dataclasses.fields(model)  # type: ignore[arg-type]  # every kind is a dataclass (base.RobotModel)
    return {f.name: float(getattr(model, f.name)) for f in fields}


def make_model(kind: str, params: Mapping[str, Any]) -> RobotModel:
    """The model of `kind` with `params` (a subset of its fields); ValueError naming the offending parameter.

    Every value must be a finite number within the kind's `param_range` for it: what a robot announces is an
    input to the planner and to every other robot's safety rows.
    """
    import dataclasses
    import math

    cls = robot_kind(kind)
    known = {f.name for f in dataclasses.fields(cls)}  # type: ignore[arg-type]  # a dataclass, as above
    for name, v in params.items():
        if name not in known:
            raise ValueError(f"{name}: not a parameter of a {kind} (it has {', '.join(sorted(known))})")
        lo, hi = cls.param_range[name]
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or not lo <= v <= hi:
            raise ValueError(f"{name}: must be a number in [{lo:g}, {hi:g}] for a {kind}")
    return cls(**{n: float(v) for n, v in params.items()})


__all__ = [
    "make_model",
    "model_params",
    "ROBOT_KINDS",
    "KindStyle",
    "RobotModel",
    "SingleIntegrator",
    "Unicycle",
    "ground_kinds",
    "heading",
    "nominal_step",
    "robot_kind",
    "wrap_angle",
    "wrap_heading",
]
