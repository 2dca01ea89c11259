"""Robot models, the simulated world and the barrier-certificate safety filter (the bottom layer).

    from sim import Unicycle, SingleIntegrator, safety_filter, pose_filter

`safety_filter` is `sim.safety.create_safety_filter` (its public name);
`pose_filter` wraps a filter with the Robotarium's certificate signature
(inputs (2, N), poses (3, N)). Names are imported lazily, so a robot process
that needs only the models does not load the QP solver.
"""
from importlib import import_module

_EXPORTS = {  # public name: (module, attribute)
    "Unicycle": ("sim.kinds", "Unicycle"), "SingleIntegrator": ("sim.kinds", "SingleIntegrator"),
    "RobotModel": ("sim.kinds", "RobotModel"), "ROBOT_KINDS": ("sim.kinds", "ROBOT_KINDS"),
    "safety_filter": ("sim.safety", "create_safety_filter"), "FilterFn": ("sim.safety", "FilterFn"),
    "pose_filter": ("sim.columns", "pose_filter"), "PoseFilterFn": ("sim.columns", "PoseFilterFn"),
    "states_from_poses": ("sim.columns", "states_from_poses"),
    "poses_from_states": ("sim.columns", "poses_from_states"), "Arena": ("sim.world", "Arena"),
}
__all__ = sorted(_EXPORTS)


def __getattr__(name):
    if name in _EXPORTS:
        module, attr = _EXPORTS[name]
        return getattr(import_module(module), attr)
    raise AttributeError(f"module 'sim' has no attribute {name!r}")
