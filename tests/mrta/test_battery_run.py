"""A short embedded run of persistent.toml: the charge column discharges by the model, charges.png is drawn."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from mrta.config import load_scenario
from mrta.run.charge_plot import plot_charges
from mrta.run.embedded import run_embedded
from mrta.run.persistence import persistence
from mrta.run.trace import robot_series


def test_the_trace_charge_follows_the_model_and_the_figure_is_drawn(tmp_path):
    sc = load_scenario("persistent")
    sc = replace(sc, duration=90 * sc.dt)
    data = run_embedded(sc, "baseline").trace.arrays()
    b = sc.robots[1].battery  # r2: far from the station, never charging in these steps
    rs = robot_series(data, "r2")
    # E[k+1] = E[k] - dt (idle + per_input |w_applied|), w applied = R(theta) diag(1, l_p) u: |w| = hypot(v, l_p omega)
    speed = np.hypot(rs["u1"], 0.05 * rs["u2"])
    expected = b.start - np.concatenate([[0.0], np.cumsum(sc.dt * (b.drain_idle + b.drain_per_input * speed))[:-1]])
    assert np.allclose(rs["charge"], expected, rtol=0, atol=1e-9)
    figures = persistence(data, ["west", "east"], ["station"])
    assert figures["robots"]["r1"]["charges"] == 1  # r1 starts low: it leaves for the station at once
    assert all(math.isfinite(v["min_charge"]) and v["min_charge"] > 0 for v in figures["robots"].values())
    path = plot_charges(sc, data, tmp_path / "charges.png")
    assert path.stat().st_size > 10_000
