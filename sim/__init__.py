"""Robot models, the simulated world and the barrier-certificate safety filter (the bottom layer).

    from mrta.sim import Unicycle, SingleIntegrator, safety_filter, pose_filter

`safety_filter` is `mrta.sim.safety.create_safety_filter` (its public name);
`pose_filter` wraps a filter with the Robotarium's certificate signature
(inputs (2, N), poses (3, N)). Names are imported lazily, so a robot process
that needs only the models does not load the QP solver.
"""

from importlib import import_module
from typing import Any

_EXPORTS = {  # public name: (module, attribute)
    "Unicycle": ("mrta.sim.kinds", "Unicycle"),
    "SingleIntegrator": ("mrta.sim.kinds", "SingleIntegrator"),
    "RobotModel": ("mrta.sim.kinds", "RobotModel"),
    "ROBOT_KINDS": ("mrta.sim.kinds", "ROBOT_KINDS"),
    "safety_filter": ("mrta.sim.safety", "create_safety_filter"),
    "FilterFn": ("mrta.sim.safety", "FilterFn"),
    "pose_filter": ("mrta.sim.columns", "pose_filter"),
    "PoseFilterFn": ("mrta.sim.columns", "PoseFilterFn"),
    "states_from_poses": ("mrta.sim.columns", "states_from_poses"),
    "poses_from_states": ("mrta.sim.columns", "poses_from_states"),
    "Arena": ("mrta.sim.world", "Arena"),
}
__all__ = sorted(_EXPORTS)


def __getattr__(name: str) -> Any:
    if name in _EXPORTS:
        module, attr = _EXPORTS[name]
        return getattr(import_module(module), attr)
    raise AttributeError(f"module 'sim' has no attribute {name!r}")
