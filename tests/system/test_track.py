"""The `track` task kind (a moving goal), measured from the traces of `mrta run track --mode both`.

The claim and its bound. The robot holding "patrol" has the row
    -2 (p - g)^T w + delta >= -2 (p - g)^T g' + k ||p - g||^2,   delta <= delta_max / kappa (its top task),
so V = ||p - g(t)||^2 obeys dV/dt = 2 (p - g)^T (w - g') <= -k V + delta_max / kappa, and
    V(t) <= V(0) exp(-k t) + delta_max / (kappa k)
as long as the row is feasible: the robot must produce |g'| + k |p - g| / 2, here at most
0.05 + 0.08 * 0.2 / 2 = 0.058 m/s, well inside the 0.2 m/s speed limit (and the goal's speed is at most
TRACK_SPEED_MAX = 0.1 m/s by the scenario check). With k = 0.08 1/s and delta_max / kappa = 1e-3 the
floor is sqrt(1e-3 / 0.08) = 0.112 m. After SETTLE = 40 s the start gap's share is V(0) e^(-3.2) (4 %
of it), so the error must stay below sqrt(V(0) e^(-k SETTLE) + delta_max / (kappa k)) + EULER, EULER =
5 mm for the explicit Euler steps of the unicycle (its look-ahead point turns with the body within a
step). Without the feed-forward term d_t h the robot would lag |g'| / (k / 2) = 1.25 m behind (the
sign is checked in tests/allocator/test_tasks.py).
"""

import json
import math
import os
import subprocess
import sys

import numpy as np
import pytest

from mrta.config import load_scenario
from mrta.run.trace import load_trace

SETTLE = 40.0  # s
EULER = 0.005  # m


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    out = tmp_path_factory.mktemp("track")
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1", MPLBACKEND="Agg")
    proc = subprocess.run(
        [sys.executable, "-m", "mrta.cli", "run", "track", "--mode", "both", "--out", str(out)],
        capture_output=True,
        text=True,
        env=env,
        timeout=1800,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    return {
        mode: (load_trace(out / mode / "trace.csv"), json.loads((out / mode / "summary.json").read_text()), out / mode)
        for mode in ("robust", "baseline")
    }


@pytest.mark.parametrize("mode", ["robust", "baseline"])
def test_the_patrolling_robot_keeps_up_with_the_moving_goal(runs, mode):
    sc = load_scenario("track")
    patrol = next(t.task for t in sc.tasks if t.id == "patrol")
    k, floor = sc.gamma.gain, sc.params.delta_max / sc.params.kappa / sc.gamma.gain
    data, summary, _ = runs[mode]
    held = data["task"] == "patrol"
    steps = np.unique(data["step"])
    assert np.array_equal(np.sort(data["step"][held]), steps)  # exactly one holder at every step
    holders = set(data["robot"][held])
    assert holders == {"r1"}, holders  # the only robot that counts for it, never handed over
    t, px, py, energy = (data[c][held] for c in ("t", "px", "py", "energy"))
    g = np.array([patrol.marker(float(tk)) for tk in t])
    err = np.hypot(px - g[:, 0], py - g[:, 1])
    assert np.allclose(energy, err**2, rtol=0, atol=1e-12)  # trace.csv's energy is ||p - g(t)||^2
    v0 = err[0] ** 2
    assert math.hypot(0.05, 0.0) + k * err[0] / 2 < 0.2  # the row is feasible from the start
    envelope = np.sqrt(v0 * np.exp(-k * t) + floor) + EULER
    assert np.all(err <= envelope), (
        f"worst excess {np.max(err - envelope):.4f} m at t = {t[np.argmax(err - envelope)]:.1f} s"
    )
    late = t >= SETTLE
    bound = math.sqrt(v0 * math.exp(-k * SETTLE) + floor) + EULER
    assert err[late].max() <= bound, f"{err[late].max():.4f} m > {bound:.4f} m after {SETTLE} s"
    assert summary["safety"]["collisions"] == 0 and summary["safety"]["out_of_arena"] == 0


def test_outputs_draw_the_moving_goal(runs):
    for mode in ("robust", "baseline"):
        d = runs[mode][2]
        for name in ("arena.png", "energy.png", "recording.rrd"):
            assert (d / name).stat().st_size > 1000, name
