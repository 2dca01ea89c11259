"""The compiled kernels (numba, `cache=True`): compiled once per install, loaded by every later process.

A kernel's first call compiles it and writes its machine code to the cache beside its source
(__pycache__): all of them take ~15 s on a quiet core, minutes on a loaded machine (an allocator
compiling next to 64 agents missed the bench's 120 s readiness wait). Every later process loads
them (~0.5 s). So `make setup` compiles them (`python -m mrta.run.kernels`), and the benches do
it in a child process before timing anything, in case a source was edited since: no run, test
or real-time node then pays a compilation. The kernels: the MIQP's pair QP and assignment (from empty,
and improved from a start: mrta.allocator.miqp), the safety filter's projection and pair rows
(mrta.sim.projection, mrta.sim.cluster_projection,
mrta.sim.pair_kernel), the GP's one-state Psi (mrta.learner.posterior).
"""

from __future__ import annotations

import os
import subprocess
import sys
import time

LOADED_WITHIN = 5.0  # s: a child that took longer compiled (loading them all, imports included, takes ~2 s)


def warm_up() -> None:
    """Compile (first time) or load every compiled kernel, each by one tiny call."""
    import numpy as np

    from mrta.allocator import miqp
    from mrta.learner.gp import DisturbanceGP
    from mrta.sim import pair_kernel
    from mrta.sim.cluster_projection import warm_up as clusters_warm_up
    from mrta.sim.projection import warm_up as projection_warm_up

    miqp.warm_up()
    projection_warm_up()
    clusters_warm_up()
    pair_kernel.warm_up()
    rng = np.random.default_rng(0)
    X = rng.uniform(-1.0, 1.0, (8, 3))
    DisturbanceGP().fit(X, 0.01 * X, optimize=False).psi(X[0])


def compile_in_child(say=print) -> float:
    """Compile or load the kernels in a child process (after it, every process loads them); says so if it
    compiled. Returns its seconds."""
    t0 = time.perf_counter()
    subprocess.run(
        [sys.executable, "-m", "mrta.run.kernels"], check=True, env={**os.environ, "OPENBLAS_NUM_THREADS": "1"}
    )
    took = time.perf_counter() - t0
    if took > LOADED_WITHIN:
        say(
            f"compiled kernels: {took:.1f} s in a child process (their source is new to this install, or was "
            f"edited), not timed: every process from here on loads them from the cache"
        )
    return took


if __name__ == "__main__":
    warm_up()
