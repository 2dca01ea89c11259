"""The task-allocation MIQP and the adaptive allocator around it (an algorithm core).

    from allocator import AdaptiveAllocator, TeamConfig, Decision, solve, solve_instance

Names are imported lazily: every robot process imports this package (through
the scenario module), and the solver's scipy import would cost it a second at start.
"""
from importlib import import_module

_EXPORTS = {
    "AdaptiveAllocator": "allocator.controller", "Decision": "allocator.controller",
    "TeamConfig": "allocator.controller", "MODES": "allocator.controller",
    "Gamma": "allocator.rows", "BETA": "allocator.specialization",
    "InstanceError": "allocator.instance", "parse_instance": "allocator.instance",
    "solve_instance": "allocator.instance", "solve": "allocator.miqp",
    "Params": "allocator.problem", "Problem": "allocator.problem", "Solution": "allocator.problem",
}
__all__ = sorted(_EXPORTS)


def __getattr__(name):
    if name in _EXPORTS:
        return getattr(import_module(_EXPORTS[name]), name)
    raise AttributeError(f"module 'allocator' has no attribute {name!r}")
