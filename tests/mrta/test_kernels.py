"""mrta.run.kernels.warm_up reaches every compiled kernel: `make setup` and the benches rely on it so that no
run, test or node compiles one (minutes under load: an allocator doing it among 64 agents missed its start)."""

from __future__ import annotations

import pathlib
import subprocess
import sys

import mrta

# The kernels Python calls (the others are called from these, compiled with them).
ENTRIES = {
    "mrta.allocator.assignment": "_flow",
    "mrta.allocator.bounded_assignment": "_bounded_flow",
    "mrta.allocator.pair_batch": "_bounds",
    "mrta.allocator.pair_farkas": "best_certificate",
    "mrta.allocator.pair_qp": "_solve_all",
    "mrta.allocator.reassign": "_cancel",
    "mrta.learner.posterior": "_psi_one",
    "mrta.sim.cluster_projection": "project_clusters",
    "mrta.sim.pair_kernel": "pair_rows",
    "mrta.sim.projection": "project",
}

# Modules whose kernels only compiled code calls: compiled into their caller's (and cached with it).
CALLED_FROM = {
    "mrta.allocator.pair_dual": "mrta.allocator.pair_qp",
    "mrta.allocator.pair_lines": "mrta.allocator.pair_qp",
    "mrta.allocator.pair_pattern": "mrta.allocator.pair_qp",
    "mrta.allocator.pair_steps": "mrta.allocator.pair_qp",
}

PROBE = f"""
import importlib
from mrta.run import kernels
kernels.warm_up()
for name, attr in {ENTRIES!r}.items():
    print(name, attr, len(getattr(importlib.import_module(name), attr).signatures))
"""


def test_warm_up_compiles_or_loads_every_entry_kernel():
    out = subprocess.run(
        [sys.executable, "-c", PROBE],
        capture_output=True,
        text=True,
        timeout=600,
        env={"OPENBLAS_NUM_THREADS": "1", "PATH": "/usr/bin:/bin"},
    )
    assert out.returncode == 0, out.stderr[-2000:]
    counts = {line.split()[0]: int(line.split()[2]) for line in out.stdout.strip().splitlines()}
    assert set(counts) == set(ENTRIES) and all(n >= 1 for n in counts.values()), out.stdout


def test_every_module_with_a_kernel_is_listed():
    root = pathlib.Path(mrta.__file__).resolve().parent.parent
    with_kernels = {
        ".".join(["mrta", *p.relative_to(root).with_suffix("").parts]).replace("mrta.mrta.", "mrta.")
        for pkg in ("allocator", "sim", "learner", "agents", "mrta")
        for p in (root / pkg).rglob("*.py")
        if "njit(" in p.read_text()
    }
    assert with_kernels == set(ENTRIES) | set(CALLED_FROM) and set(CALLED_FROM.values()) <= set(ENTRIES)
