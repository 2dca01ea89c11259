"""`np`: numpy, imported at its first use, for the modules a robot process imports (issue 12: lean agents).

    from mrta.sim.lazy import np

An agent stepping its simulated body imports the robot kinds, the scenario parser and
the task kinds, but calls none of their array methods: with this stand-in for
`import numpy as np` it never loads numpy (~20 MB resident, 0.1 s at start). The first
attribute read imports numpy and keeps the attribute on the stand-in, so every later
read costs what a module attribute does (a local `import numpy` in each method would
cost a lookup per call on the allocator's hot path). Annotations stay strings
(`from __future__ import annotations`); no module-level code may read an attribute,
or the import is no longer lazy (tests/agents/test_lean.py checks that an agent
process has no numpy in sys.modules).
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any


class LazyModule:
    """Stands for the module `name`, imported when the first attribute is read."""

    def __init__(self, name: str) -> None:
        self._name = name

    def __getattr__(self, attr: str) -> Any:  # called only for attributes not yet kept
        if attr.startswith("__") and attr.endswith("__"):
            raise AttributeError(attr)  # copy/pickle/inspect probing the stand-in: not a reason to import
        value = getattr(importlib.import_module(self._name), attr)
        setattr(self, attr, value)
        return value

    def __repr__(self) -> str:
        return f"<lazy module {self._name!r}>"


if TYPE_CHECKING:  # the type checker sees numpy itself
    import numpy as np
else:
    np = LazyModule("numpy")

__all__ = ["LazyModule", "np"]
