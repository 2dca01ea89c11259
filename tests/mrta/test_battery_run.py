"""A short embedded run of persistent.toml: the charge column discharges by the model, charges.png is drawn."""

from __future__ import annotations

import importlib.util
import math
from dataclasses import replace
from pathlib import Path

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


def test_the_recording_and_the_live_view_carry_the_charges(tmp_path):
    """recording.rrd (the finished trace) and the live log: one charge series per robot, one value per step."""
    import pytest

    pytest.importorskip("rerun")
    spec = importlib.util.spec_from_file_location("test_viz_reader", Path(__file__).with_name("test_viz.py"))
    reader = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(reader)  # tests/mrta/test_viz.py's read_rrd: a recording's entities, read back
    read_rrd = reader.read_rrd

    from mrta.run import viz, viz_live, viz_sinks, viz_trace

    sc = load_scenario("persistent")
    steps = 20
    sc = replace(sc, duration=steps * sc.dt)
    data = run_embedded(sc, "baseline").trace.arrays()
    ents, _, _ = read_rrd(viz_trace.write_trace_recording(sc, data, tmp_path / "recording.rrd"))
    for rid in sc.robot_ids:
        assert ents[viz.charge_path(rid)]["temporal"] == steps, rid
    path = tmp_path / "live.rrd"
    rec = viz_sinks.open_recording(recording_id="live-b", save_path=path, scenario=sc)
    rs = {r: robot_series(data, r) for r in sc.robot_ids}
    for k in range(steps):
        col = [rs[r]["px"][k] for r in sc.robot_ids]
        viz_live.log_step(
            rec,
            k,
            k * sc.dt,
            sc.robot_ids,
            ["unicycle"] * 4,
            col,
            col,
            col,
            [""] * 4,
            [0.0] * 4,
            np.ones((4, len(sc.task_ids))),
            sc.task_set(),
            charges=[rs[r]["charge"][k] for r in sc.robot_ids],
        )
    viz_live.flush_live(rec)
    rec.flush()
    del rec
    live, _, _ = read_rrd(path)
    assert live[viz.LIVE_CHARGE]["temporal"] == len(range(0, steps, viz_live.LIVE_SERIES_STRIDE))  # a line per robot
