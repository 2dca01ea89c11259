"""The layers import one way, and no module imports itself back through others.

Every source module's imports are read with `ast` (module level, inside functions,
`from X import Y` with Y a submodule or a name, `import_module("X")` with a constant,
and the lazy `_EXPORTS` tables of the package inits), mapped to their layers:

    0  mrta.sim, mrta.errors, mrta.validate            (models, world, safety filter; the bottom)
    1  mrta.allocator, mrta.learner                    (the algorithm cores)
    2  mrta.wire, mrta.config, mrta.run, mrta.secure   (the shared runtime)
    3  mrta.agents, mrta.allocator.node, mrta.learner.node (the process nodes)
    4  mrta.cli, mrta.launch, mrta.bench               (the entry points)

A module may import its own layer or a lower one, never a higher one; and the
import graph between modules has no cycle.
"""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
# Installed name -> the repository folder it comes from (pyproject's package-dir).
PACKAGES = {
    "mrta.sim": "sim",
    "mrta.allocator": "allocator",
    "mrta.learner": "learner",
    "mrta.agents": "agents",
    "mrta": "mrta",
}

# The most specific prefix wins: mrta.allocator.node is a node, mrta.allocator.problem a core.
LAYERS = {
    "mrta.sim": 0,
    "mrta": 0,
    "mrta.errors": 0,
    "mrta.validate": 0,
    "mrta.allocator": 1,
    "mrta.learner": 1,
    "mrta.wire": 2,
    "mrta.config": 2,
    "mrta.run": 2,
    "mrta.secure": 2,
    "mrta.agents": 3,
    "mrta.allocator.node": 3,
    "mrta.learner.node": 3,
    "mrta.cli": 4,
    "mrta.launch": 4,
    "mrta.bench": 4,
}
LAYER_NAMES = ("sim/bottom", "algorithm cores", "shared runtime", "process nodes", "entry points")


def source_modules() -> dict[str, Path]:
    """Dotted module name -> file, for every .py of the project's packages."""
    out = {}
    for name, folder in PACKAGES.items():
        for path in sorted((ROOT / folder).rglob("*.py")):
            parts = [*name.split("."), *path.relative_to(ROOT / folder).with_suffix("").parts]
            if parts[-1] == "__init__":
                parts.pop()
            out[".".join(parts)] = path
    return out


def layer_of(module: str) -> int | None:
    parts = module.split(".")
    for n in range(len(parts), 0, -1):
        if ".".join(parts[:n]) in LAYERS:
            return LAYERS[".".join(parts[:n])]
    return None


def _resolve(module: str, name: str | None, modules: dict) -> str | None:
    """The project module an import names: `from module import name` is module.name when that is a module."""
    if name is not None and f"{module}.{name}" in modules:
        return f"{module}.{name}"
    return module if module in modules else None


def imports_of(module: str, path: Path, modules: dict) -> list[tuple[str, int]]:
    """(imported project module, line) for every import in the file, wherever it is."""
    tree = ast.parse(path.read_text(encoding="utf-8"), str(path))
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    found = []
    for node in ast.walk(tree):
        names: list[tuple[str, str | None]] = []
        if isinstance(node, ast.Import):
            names = [(a.name, None) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:  # relative: from . import x, from ..y import z
                anchor = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join(anchor + ([base] if base else []))
            names = [(base, a.name) for a in node.names]
        elif (
            isinstance(node, ast.Call)
            and getattr(node.func, "attr", getattr(node.func, "id", "")) == "import_module"
            and node.args
            and isinstance(node.args[0], ast.Constant)
            and isinstance(node.args[0].value, str)
        ):
            names = [(node.args[0].value, None)]
        elif (
            isinstance(node, ast.Assign)
            and any(getattr(t, "id", "") == "_EXPORTS" for t in node.targets)
            and isinstance(node.value, ast.Dict)
        ):  # lazy exports: imported on first use
            names = [(v.value, None) for v in node.value.values if isinstance(v, ast.Constant)]
        for mod, name in names:
            target = _resolve(mod, name, modules)
            if target is not None and target != module:
                found.append((target, node.lineno))
    return found


def import_graph() -> dict[str, list[tuple[str, int]]]:
    modules = source_modules()
    return {m: imports_of(m, p, modules) for m, p in modules.items()}


def find_cycle(graph: dict[str, list]) -> list[str] | None:
    """One import cycle [a, b, ..., a], or None (depth-first search, colouring the modules)."""
    state: dict[str, int] = {}  # 1: on the current path, 2: done
    path: list[str] = []

    def visit(m: str) -> list[str] | None:
        state[m] = 1
        path.append(m)
        for target, _ in graph.get(m, ()):
            if state.get(target) == 1:
                return path[path.index(target) :] + [target]
            if target not in state and (cycle := visit(target)) is not None:
                return cycle
        path.pop()
        state[m] = 2
        return None

    for m in sorted(graph):
        if m not in state and (cycle := visit(m)) is not None:
            return cycle
    return None


def test_every_module_has_a_layer():
    missing = [m for m in source_modules() if layer_of(m) is None]
    assert not missing, f"modules with no layer (add them to LAYERS here and to the README's table): {missing}"


def test_imports_go_one_way_down_the_layers():
    graph = import_graph()
    against = [
        f"{source_modules()[m].relative_to(ROOT)}:{line}: {m} (layer {layer_of(m)}, "
        f"{LAYER_NAMES[layer_of(m)]}) imports {t} (layer {layer_of(t)}, {LAYER_NAMES[layer_of(t)]})"
        for m, edges in sorted(graph.items())
        for t, line in edges
        if layer_of(m) is not None and layer_of(t) is not None and layer_of(t) > layer_of(m)
    ]
    assert not against, "imports against the layer order:\n" + "\n".join(against)


def test_no_import_cycle():
    cycle = find_cycle(import_graph())
    assert cycle is None, "import cycle: " + " -> ".join(cycle)


def test_the_scanner_sees_every_kind_of_import(tmp_path):
    """The checks above can fail: a function-level, a from-import of a submodule, a relative and a lazy import."""
    pkg = tmp_path / "p"
    pkg.mkdir()
    (pkg / "__init__.py").write_text('_EXPORTS = {"X": "p.lazy"}\n')
    (pkg / "a.py").write_text(
        "def f():\n    from p import b\n    import p.c\n    from .d import g\n    importlib.import_module('p.e')\n"
    )
    for name in "bcde":
        (pkg / f"{name}.py").write_text("g = 1\n")
    (pkg / "lazy.py").write_text("")
    modules = {"p": pkg / "__init__.py", **{f"p.{n}": pkg / f"{n}.py" for n in ("a", "b", "c", "d", "e", "lazy")}}
    assert sorted(t for t, _ in imports_of("p.a", modules["p.a"], modules)) == ["p.b", "p.c", "p.d", "p.e"]
    assert [t for t, _ in imports_of("p", modules["p"], modules)] == ["p.lazy"]
    assert find_cycle({"x": [("y", 1)], "y": [("z", 2)], "z": [("x", 3)]}) == ["x", "y", "z", "x"]
    assert find_cycle({"x": [("y", 1)], "y": [], "z": [("y", 1)]}) is None
