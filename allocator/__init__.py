"""The task-allocation MIQP and the adaptive allocator around it (an algorithm core).

    from mrta.allocator import AdaptiveAllocator, TeamConfig, Decision, solve, solve_instance

Names are imported lazily: every robot process imports this package (through
the scenario module), and the solver's scipy import would cost it a second at start.
"""

from importlib import import_module
from typing import Any

_EXPORTS = {
    "AdaptiveAllocator": "mrta.allocator.controller",
    "Decision": "mrta.allocator.decision",
    "TeamConfig": "mrta.allocator.controller",
    "MODES": "mrta.allocator.controller",
    "Gamma": "mrta.allocator.rows",
    "BETA": "mrta.allocator.specialization",
    "InstanceError": "mrta.allocator.instance_json",
    "parse_instance": "mrta.allocator.instance_json",
    "solve_instance": "mrta.allocator.instance_json",
    "solve": "mrta.allocator.miqp",
    "Params": "mrta.allocator.problem",
    "Problem": "mrta.allocator.problem",
    "Solution": "mrta.allocator.problem",
}
__all__ = sorted(_EXPORTS)


def __getattr__(name: str) -> Any:
    if name in _EXPORTS:
        return getattr(import_module(_EXPORTS[name]), name)
    raise AttributeError(f"module 'allocator' has no attribute {name!r}")
