"""The public library API (README "Use it as a library"): what it exports, that it stays lazy, and its docstrings."""

from __future__ import annotations

import dataclasses
import inspect
import re
import subprocess
import sys

import pytest
from kit import CHILD_GUARD

from mrta import allocator, learner, sim

PACKAGES = (allocator, learner, sim)
NAMED_IN_THE_README = {
    "mrta.allocator": {"AdaptiveAllocator", "TeamConfig", "Decision", "solve", "solve_instance"},
    "mrta.learner": {"OnlineLearner", "DisturbanceGP"},
    "mrta.sim": {"Unicycle", "SingleIntegrator", "safety_filter", "pose_filter"},
}


def _public_callables():
    """(qualified name, object) for every exported function and class and their public methods."""
    for package in PACKAGES:
        for name in package.__all__:
            obj = getattr(package, name)
            if inspect.isfunction(obj):
                yield f"{package.__name__}.{name}", obj
            elif inspect.isclass(obj):
                yield f"{package.__name__}.{name}", obj
                for attr, member in vars(obj).items():
                    if attr.startswith("_"):  # __init__ included: its parameters are the class docstring's
                        continue
                    member = member.fget if isinstance(member, property) else getattr(member, "__func__", member)
                    if inspect.isfunction(member):
                        yield f"{package.__name__}.{name}.{attr}", member


def _commented_field(obj, name: str) -> bool:
    """A dataclass field documented where it is declared: `name: type = default  # meaning, unit`."""
    if not (inspect.isclass(obj) and dataclasses.is_dataclass(obj)):
        return False
    return re.search(rf"^\s+{re.escape(name)}\s*:[^\n]*#", inspect.getsource(obj), re.M) is not None


def test_the_readme_names_are_exported():
    for package in PACKAGES:
        missing = NAMED_IN_THE_README[package.__name__] - set(package.__all__)
        assert not missing, f"{package.__name__} does not export {missing}"
        for name in package.__all__:
            assert getattr(package, name) is not None
        with pytest.raises(AttributeError):
            _ = package.no_such_name


def test_safety_filter_has_one_home():
    from mrta.sim.safety import create_safety_filter

    assert sim.safety_filter is create_safety_filter


def test_every_public_function_and_class_has_a_docstring_naming_its_parameters():
    undocumented, unnamed, untyped = [], [], []
    for qualname, obj in _public_callables():
        doc = inspect.getdoc(obj) or ""
        if not doc.strip():
            undocumented.append(qualname)
            continue
        target = obj.__init__ if inspect.isclass(obj) else obj
        if inspect.isclass(obj) and target is object.__init__:
            continue
        try:
            params = inspect.signature(target).parameters.values()
        except (TypeError, ValueError):
            continue
        for p in params:
            if p.name in ("self", "cls") or p.kind in (p.VAR_POSITIONAL, p.VAR_KEYWORD):
                continue
            if p.name not in doc and not _commented_field(obj, p.name):
                unnamed.append(f"{qualname}({p.name})")
            if p.annotation is inspect.Parameter.empty:
                untyped.append(f"{qualname}({p.name})")
    assert not (undocumented or unnamed or untyped), (
        f"no docstring: {undocumented}\n"
        f"parameters the docstring does not name: {unnamed}\n"
        f"parameters without a type annotation: {untyped}"
    )


def test_importing_the_packages_loads_no_heavy_dependency():
    """Every robot process imports these packages; the solver stack (scipy, piqp, scikit-learn) must wait until used."""
    code = (
        "import sys; from mrta import allocator, learner, sim; from mrta.sim import Unicycle; "
        "print(sorted(m for m in ('scipy', 'piqp', 'sklearn', 'mrta.allocator.miqp') if m in sys.modules))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, timeout=CHILD_GUARD)
    assert out.stdout.strip() == "[]"
