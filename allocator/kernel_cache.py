"""Compiled kernels that call kernels of other modules kept in step with them.

numba checks a cached kernel against its own source file only (time and size): a kernel calling one from
another module keeps that callee's old machine code after the other module is edited, and runs it. So the
modules of one compiled engine share a key, a hash of all their sources, kept beside their cache; when it
changes, their cached kernels are removed and compile again on first use.
"""

from __future__ import annotations

import hashlib
import inspect
from pathlib import Path
from types import ModuleType
from typing import Any


def _dispatchers(modules: tuple[ModuleType, ...]) -> list[Any]:
    return [v for m in modules for v in vars(m).values() if hasattr(v, "py_func") and hasattr(v, "_cache")]


def keep_in_step(name: str, modules: tuple[ModuleType, ...]) -> bool:
    """Drop the modules' cached kernels when any of their sources changed since the key `name` was written
    (before any of them is loaded: call at import). Returns whether it dropped them."""
    kernels = _dispatchers(modules)
    sources = sorted({Path(inspect.getfile(k.py_func)) for k in kernels})
    h = hashlib.sha256()
    for path in sources:
        h.update(path.read_bytes())
    key = h.hexdigest()
    dropped = False
    for folder in {Path(str(getattr(k._cache, "_cache_path", ""))) for k in kernels} - {Path()}:
        keyfile = folder / f"{name}.kernels-key"
        try:
            if keyfile.read_text() == key:
                continue
        except OSError:
            pass  # no key yet: drop whatever is there
        try:
            for path in sources:
                for stale in [*folder.glob(f"{path.stem}.*.nbi"), *folder.glob(f"{path.stem}.*.nbc")]:
                    stale.unlink(missing_ok=True)
            folder.mkdir(parents=True, exist_ok=True)
            keyfile.write_text(key)
            dropped = True
        except OSError:
            pass  # a read-only cache: numba compiles in memory then
    return dropped
