"""mrta.run.viz: the .rrd of a run reads back with the entity paths and one sample per step."""

from __future__ import annotations

import math
import shutil
import socket
import subprocess
import sys
import urllib.request
from collections import defaultdict
from dataclasses import replace

import numpy as np
import pytest
from kit import CHILD_GUARD, scalars_by_step

from mrta.run import viz, viz_live, viz_sinks, viz_trace
from mrta.run.trace import Trace, robot_series

rerun = pytest.importorskip("rerun")
from rerun.chunk import RrdReader  # noqa: E402 (after the importorskip)

STEPS = 200
DT = 0.033


@pytest.fixture(scope="module", autouse=True)
def no_rerun_analytics():
    """Opt out of Rerun's usage analytics once (the setting lives in the user's rerun config)."""
    cli = viz_sinks._rerun_cli()
    if cli:
        try:
            subprocess.run([cli, "analytics", "disable"], capture_output=True, timeout=30, check=False)
        except (OSError, subprocess.TimeoutExpired):
            pass
    yield


def synthetic_trace(sc, steps=STEPS) -> Trace:
    """2 robots, 2 tasks; they swap tasks half way; the solver is infeasible for one step."""
    goals = {t.id: np.array(t.task.goal) for t in sc.tasks}
    tr = Trace(sc.task_ids)
    pos = {r.id: np.array([r.x, r.y]) for r in sc.robots}
    for k in range(steps):
        late = k >= steps // 2
        held = {"a": "t2" if late else "t1", "q": "t1" if late else "t2"}
        for r in sc.robots:
            g = goals[held[r.id]]
            v = np.clip(0.8 * (g - pos[r.id]), -0.3, 0.3)
            pos[r.id] = pos[r.id] + v * DT
            tr.add(
                {
                    "step": k,
                    "t": k * DT,
                    "robot": r.id,
                    "kind": r.kind,
                    "x": float(pos[r.id][0]),
                    "y": float(pos[r.id][1]),
                    "theta": float(np.arctan2(v[1], v[0])) if r.kind == "unicycle" else 0.0,
                    "px": float(pos[r.id][0]),
                    "py": float(pos[r.id][1]),
                    "task": held[r.id],
                    "energy": float(np.sum((pos[r.id] - g) ** 2)),
                    "u1": float(v[0]),
                    "u2": float(v[1]),
                    "wx": float(v[0]),
                    "wy": float(v[1]),
                    "solver": "infeasible" if k == 50 else "optimal",
                    "s_t1": max(0.0, 1.0 - k / steps),
                    "s_t2": 1.0,
                }
            )
    return tr


def read_rrd(path):
    """{entity path: {'static': rows, 'temporal': rows, 'cols': set}}, the recording and blueprint entries."""
    reader = RrdReader(path)
    out = defaultdict(lambda: {"static": 0, "temporal": 0, "cols": set(), "steps": []})
    for chunk in reader.stream().to_chunks():
        e = out[chunk.entity_path.lstrip("/")]
        batch = chunk.to_record_batch()
        e["cols"].update(batch.schema.names)
        if chunk.is_static:
            e["static"] += chunk.num_rows
        else:
            e["temporal"] += chunk.num_rows
            if "step" in batch.schema.names:
                e["steps"] += batch.column("step").to_pylist()
    return dict(out), reader.recordings(), reader.blueprints()


@pytest.fixture(scope="module")
def data(scenario):
    return synthetic_trace(scenario).arrays()


def test_entity_paths():
    assert (viz.ARENA, viz.REGIONS, viz.TASKS, viz.ROBOTS, viz.ASSIGNMENT) == (
        "world/arena",
        "world/regions",
        "world/tasks",
        "world/robots",
        "world/assignment",
    )
    assert viz.trail_path("r1") == "world/trails/r1"
    assert viz.energy_path("r1") == "energy/r1" and viz.ENERGY_SUM == "energy/sum"
    assert viz.specialization_path("r1", "t2") == "specialization/r1/t2"
    assert viz.STATUS_SOLVER == "status/solver"
    assert viz.APP_ID == "mrta"


def test_blueprint_builds(scenario):
    assert viz.blueprint(scenario) is not None
    assert viz.blueprint(None) is not None


def _plots(container) -> list:
    out = []
    for child in getattr(container, "contents", None) or []:
        out += [child] if type(child).__name__ == "TimeSeriesView" else _plots(child)
    return out


@pytest.mark.parametrize("window", [None, viz.LIVE_WINDOW, 7.5])
def test_a_live_blueprint_shows_its_plots_last_seconds_and_a_finished_run_all(scenario, window):
    plots = _plots(viz.blueprint(scenario, window).root_container)
    assert len(plots) >= 3
    for view in plots:
        ranges = view.properties.get("VisibleTimeRanges")
        if window is None:
            assert ranges is None  # the whole run
            continue
        (rng,) = ranges.ranges.as_arrow_array().to_pylist()
        assert rng["timeline"] == viz.TIMELINE_TIME
        assert (rng["range"]["start"], rng["range"]["end"]) == (-round(window * 1e9), 0)  # ns before the cursor


def test_open_recording_is_not_the_global_one(tmp_path):
    rec = viz_sinks.open_recording(recording_id="solo", save_path=tmp_path / "x.rrd")
    try:
        assert rec.get_application_id() == "mrta"
        assert rec.get_recording_id() == "solo"
        assert rerun.get_global_data_recording() is not rec
    finally:
        viz_sinks.close_recording(rec)


def test_trace_recording_round_trips(tmp_path, scenario, data):
    path = viz_trace.write_trace_recording(scenario, data, tmp_path / "recording.rrd", recording_id="rt-1")
    assert path.exists() and path.stat().st_size > 10_000
    ents, recordings, blueprints = read_rrd(path)
    assert [(r.application_id, r.recording_id) for r in recordings] == [("mrta", "rt-1")]
    assert blueprints and all(b.application_id == "mrta" for b in blueprints)

    for static in (viz.ARENA, viz.REGIONS, viz.TASKS):
        assert ents[static]["static"] >= 1 and ents[static]["temporal"] == 0, static
    assert "LineStrips2D:strips" in ents[viz.ARENA]["cols"]
    assert "Boxes2D:labels" in ents[viz.REGIONS]["cols"]
    assert {"Points2D:positions", "Points2D:labels", "Points2D:colors"} <= ents[viz.TASKS]["cols"]

    series = (
        [viz.ENERGY_SUM]
        + [viz.energy_path(r) for r in scenario.robot_ids]
        + [viz.specialization_path(r, t) for r in scenario.robot_ids for t in scenario.task_ids]
    )
    for ent in series:
        assert "Scalars:scalars" in ents[ent]["cols"], ent
        assert ents[ent]["temporal"] == STEPS, ent
        assert sorted(ents[ent]["steps"]) == list(range(STEPS)), ent
    for ent in (viz.ROBOTS, viz.ASSIGNMENT):
        assert ents[ent]["temporal"] == STEPS, ent
    assert ents[viz.HEADINGS]["temporal"] == STEPS  # robot a is a unicycle
    for r in scenario.robot_ids:
        assert ents[viz.trail_path(r)]["temporal"] > 10
    assert ents[viz.STATUS_SOLVER]["temporal"] == 3  # optimal, infeasible, optimal again
    assert ents[viz.STATUS_ALLOCATION]["temporal"] == 2  # both robots swap once


def test_columnar_write_makes_the_same_calls_for_any_number_of_steps(tmp_path, scenario, monkeypatch):
    """What keeps the recording cheap (the embedded run must stay >= 20x real time with it on: a speed figure, for
    benchmarks, not tests): a run is sent as columns, so the recording calls do not grow with the steps."""
    calls: list = []
    for name in ("log", "send_columns"):
        real = getattr(rerun.RecordingStream, name)
        monkeypatch.setattr(
            rerun.RecordingStream,
            name,
            lambda self, *a, _real=real, _name=name, **k: (calls.append(_name), _real(self, *a, **k))[1],
        )
    counts = []
    for steps in (STEPS, 2 * STEPS):
        calls.clear()
        viz_trace.write_trace_recording(scenario, synthetic_trace(scenario, steps).arrays(), tmp_path / f"{steps}.rrd")
        counts.append({name: calls.count(name) for name in ("log", "send_columns")})
    assert counts[0] == counts[1] and counts[0]["send_columns"] > 0, counts


def _log_live(rec, scenario, data, n, ids=None):
    """n steps of `data` (the tiny scenario's trace) through viz_live.log_step; ids: other names for the robots."""
    rs = {r: robot_series(data, r) for r in scenario.robot_ids}
    kinds = [r.kind for r in scenario.robots]
    for k in range(n):
        col = lambda key, k=k: [rs[r][key][k] for r in scenario.robot_ids]
        s = np.array([[rs[r][f"s_{t}"][k] for t in scenario.task_ids] for r in scenario.robot_ids])
        viz_live.log_step(
            rec,
            k,
            k * DT,
            ids or scenario.robot_ids,
            kinds,
            col("px"),
            col("py"),
            col("theta"),
            col("task"),
            col("energy"),
            s,
            scenario.task_set(),
            solver=col("solver")[0],
            focus="a",
        )
    return rs


def test_live_logging_round_trips(tmp_path, scenario, data):
    n = 40
    path = tmp_path / "live.rrd"
    rec = viz_sinks.open_recording(recording_id="live-1", save_path=path, scenario=scenario)
    viz.log_static(rec, scenario)
    rs = _log_live(rec, scenario, data, n)
    viz_sinks.close_recording(rec)  # the plot values of the last, partial batch too
    ents, recordings, _ = read_rrd(path)
    assert recordings[0].recording_id == "live-1"
    scene = list(range(0, n, viz_live.LIVE_POSE_EVERY))
    assert sorted(ents[viz.ROBOTS]["steps"]) == scene
    assert ents[viz.HEADINGS]["temporal"] == ents[viz.ASSIGNMENT]["temporal"] == 0  # the robots' entity has both
    for chunk in RrdReader(str(path)).stream().to_chunks():  # one row each: points, headings and lines together
        if chunk.entity_path.lstrip("/") == viz.ROBOTS and not chunk.is_static:
            names = chunk.to_record_batch().schema.names
            assert {"Points2D:positions", "Arrows2D:vectors", "LineStrips2D:strips"} <= set(names), names
    sampled = list(range(0, n, viz_live.LIVE_SERIES_STRIDE))
    energy = scalars_by_step(path, viz.LIVE_ENERGY)
    assert sorted(energy) == sampled
    for k in sampled:  # one line per robot, the log10 energies; the sum's; the focus robot's every task's
        np.testing.assert_allclose(energy[k], viz.log_energy([rs[r]["energy"][k] for r in scenario.robot_ids]))
        total = sum(rs[r]["energy"][k] ** 2 for r in scenario.robot_ids)
        np.testing.assert_allclose(scalars_by_step(path, viz.ENERGY_SUM)[k], viz.log_energy([total]))
        np.testing.assert_allclose(
            scalars_by_step(path, viz.live_focus_path("a"))[k], [rs["a"]["s_t1"][k], rs["a"]["s_t2"][k]]
        )
        held = rs["q"]["task"][k]  # the others: the held task's only
        assert scalars_by_step(path, viz.LIVE_HELD)[k] == [rs["q"][f"s_{held}"][k]]
    assert ents[viz.TRAILS]["temporal"] == len(range(viz_live.LIVE_TRAIL_EVERY, n, viz_live.LIVE_TRAIL_EVERY))
    assert ents[viz.STATUS_SOLVER]["temporal"] == 1


def test_the_live_view_sends_as_many_entities_for_any_team(tmp_path, scenario, data):
    """What keeps a browser's viewer up with a big team: the messages per second of the live view do not grow with
    the robots (one entity per plot and per scene layer, every robot in it)."""
    counts = []
    for copies in (1, 8):
        path = tmp_path / f"team{copies}.rrd"
        rec = viz_sinks.open_recording(save_path=path, scenario=scenario)
        big = replace(scenario, robots=[replace(r, id=f"{r.id}{c}") for c in range(copies) for r in scenario.robots])
        wide = {key: np.tile(v, copies) if key != "robot" else v for key, v in data.items()}
        big_data = {**wide, "robot": np.concatenate([np.char.add(data["robot"], str(c)) for c in range(copies)])}
        _log_live(rec, big, big_data, 40)
        viz_sinks.close_recording(rec)
        ents, _, _ = read_rrd(path)
        counts.append(sorted(e for e, v in ents.items() if v["temporal"]))
    assert len(counts[0]) == len(counts[1]), counts


def _free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


@pytest.mark.skipif(viz_sinks._rerun_cli() is None, reason="no rerun executable")
def test_serve_web_on_loopback(scenario):
    grpc_port, web_port = _free_port(), _free_port()
    rec = viz_sinks.open_recording(
        recording_id="web-1", serve_web=True, grpc_port=grpc_port, web_port=web_port, scenario=scenario
    )
    try:
        viz.log_static(rec, scenario)
        with urllib.request.urlopen(f"http://127.0.0.1:{web_port}/", timeout=10) as resp:
            assert resp.status == 200
        if shutil.which("ss"):
            listening = subprocess.run(["ss", "-ltn"], capture_output=True, text=True).stdout
            for port in (grpc_port, web_port):
                assert f"127.0.0.1:{port} " in listening and f"0.0.0.0:{port} " not in listening
    finally:
        viz_sinks.close_recording(rec)
        viz_sinks.stop_web_viewers()


def test_live_trails_stay_bounded_however_long_the_run(tmp_path, scenario):
    """Each trail update carries at most LIVE_TRAIL_POINTS points a robot: the view's volume is flat over a run."""
    rec = viz_sinks.open_recording(recording_id="long", save_path=tmp_path / "long.rrd", scenario=scenario)
    logged: list = []
    real = rec.log

    def spy(path, entity, *a, **k):
        if path.startswith(viz.TRAILS):
            logged.append(sum(len(s) for s in entity.strips.as_arrow_array().to_pylist()))
        return real(path, entity, *a, **k)

    rec.log = spy
    ids, kinds = scenario.robot_ids, [r.kind for r in scenario.robots]
    steps = 3 * viz_live.LIVE_TRAIL_STRIDE * viz_live.LIVE_TRAIL_POINTS
    for k in range(steps):
        x = [0.001 * k, -0.001 * k]
        viz_live.log_step(
            rec,
            k,
            k * DT,
            ids,
            kinds,
            x,
            x,
            [0.0, 0.0],
            ["t1", "t2"],
            [1.0, 1.0],
            np.ones((2, len(scenario.task_ids))),
            scenario.task_set(),
        )
    viz_sinks.close_recording(rec)
    assert logged and max(logged) <= len(ids) * viz_live.LIVE_TRAIL_POINTS  # every robot's trail in one message
    assert logged[-1] == len(ids) * viz_live.LIVE_TRAIL_POINTS  # full, not growing


def test_run_connect_to_no_viewer_is_one_line_before_any_work():
    port = _free_port()
    proc = subprocess.run(
        [sys.executable, "-m", "mrta.cli", "run", "exp1", "--rerun-url", f"127.0.0.1:{port}"],
        capture_output=True,
        text=True,
        timeout=CHILD_GUARD,
    )
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    assert (
        proc.stderr.strip()
        .splitlines()[-1]
        .endswith(
            f"no Rerun viewer at 127.0.0.1:{port}: start one (`rerun`), or run without --rerun-connect/--rerun-url"
        )
    )
    assert "steps" not in proc.stderr  # nothing ran


@pytest.mark.skipif(viz_sinks._rerun_cli() is None, reason="no rerun executable")
def test_a_second_viewer_on_taken_ports_is_a_clear_error_not_the_first_ones():
    from mrta.errors import UserError

    with socket.socket() as held:  # another launch's viewer
        held.bind(("127.0.0.1", 0))
        held.listen()
        port = held.getsockname()[1]
        before = len(viz_sinks._SERVERS)
        with pytest.raises(UserError, match=rf"127.0.0.1:{port} already in use .*--grpc-port and --web-port"):
            viz_sinks.start_web_viewer(grpc_port=port, web_port=_free_port())
        assert len(viz_sinks._SERVERS) == before  # nothing started


def _scalars(path, entity) -> list:
    out = []
    for chunk in RrdReader(str(path)).stream().to_chunks():
        if chunk.entity_path.lstrip("/") == entity and not chunk.is_static:
            out += [v[0] for v in chunk.to_record_batch().column("Scalars:scalars").to_pylist()]
    return out


def test_energy_plots_show_log10_with_a_floor(tmp_path, scenario, data):
    trace = synthetic_trace(scenario).arrays()
    a = trace["robot"] == "a"
    trace["energy"][np.flatnonzero(a)[:5]] = 0.0  # an energy of 0 is drawn at the floor, never -inf
    path = viz_trace.write_trace_recording(scenario, trace, tmp_path / "log.rrd")
    shown = np.array(_scalars(path, viz.energy_path("a")))
    expected = np.log10(np.maximum(trace["energy"][a], viz.ENERGY_FLOOR))
    np.testing.assert_allclose(shown, expected)
    assert shown[:5].tolist() == [math.log10(viz.ENERGY_FLOOR)] * 5


def test_the_arena_has_axes_labelled_in_metres(tmp_path, scenario):
    path = tmp_path / "axes.rrd"
    rec = viz_sinks.open_recording(save_path=path, scenario=scenario)
    viz.log_static(rec, scenario)
    viz_sinks.close_recording(rec)
    ents, _, _ = read_rrd(path)
    assert ents[f"{viz.AXES}/ticks"]["static"] and ents[f"{viz.AXES}/labels"]["static"]
    assert viz.AXES in viz.FLIPPED  # drawn the right way up with the arena


def _luminance(rgb) -> float:
    """WCAG 2 relative luminance of an sRGB colour (0..255 channels)."""
    lin = [c / 255 / 12.92 if c / 255 <= 0.04045 else ((c / 255 + 0.055) / 1.055) ** 2.4 for c in rgb[:3]]
    return 0.2126 * lin[0] + 0.7152 * lin[1] + 0.0722 * lin[2]


def _contrast(a, b) -> float:
    hi, lo = sorted((_luminance(a), _luminance(b)), reverse=True)
    return (hi + 0.05) / (lo + 0.05)


def test_the_energy_sum_reads_on_the_viewers_light_and_dark_backgrounds(tmp_path, scenario):
    path = tmp_path / "sum.rrd"
    rec = viz_sinks.open_recording(save_path=path, scenario=scenario)
    viz.log_static(rec, scenario)
    viz_sinks.close_recording(rec)
    packed = [
        c
        for chunk in RrdReader(str(path)).stream().to_chunks()
        if chunk.entity_path.lstrip("/") == viz.ENERGY_SUM
        for row in chunk.to_record_batch().column("SeriesLines:colors").to_pylist()
        for c in row
    ]
    assert packed, "the sum's line has no colour"
    c = packed[0]
    rgb = [(c >> 24) & 255, (c >> 16) & 255, (c >> 8) & 255]  # 0xRRGGBBAA
    for background in [(255, 255, 255), (13, 16, 17)]:  # the light theme's panels, the dark theme's (#0d1011)
        assert _contrast(rgb, background) >= 3.0, (rgb, background)  # WCAG's minimum for graphics


@pytest.mark.parametrize("lines", [0, 1, 2, 3])
def test_a_legend_sits_in_a_band_below_the_specializations(lines):
    low, high = viz.s_range(lines)
    assert high > 1.0 and low < 0.0  # curves in [0, 1] stay inside
    if lines:  # the band under 0 is at least the legend's rows (18 px each of a 170 px plot)
        assert -low / (high - low) >= 18 * lines / 170
        assert low < viz.s_range(lines - 1)[0]


def test_live_view_stamps_the_wall_clock_once_a_second(tmp_path, scenario, data):
    from mrta.run.live import LiveView

    path = tmp_path / "clock.rrd"
    view = LiveView(scenario, "clock-1", None, str(path), block=True)
    rs = {r: robot_series(data, r) for r in scenario.robot_ids}
    rows = lambda k: [{key: rs[r][key][k] for key in rs[r]} | {"robot": r} for r in scenario.robot_ids]
    walls = [100.2, 100.5, 100.99, 101.0, 101.7, 104.3]  # stamps at 100.2, 101.0, 104.3
    odd = 0.0331234567  # run times in ns that are no whole microseconds
    for k, wall in enumerate(walls):
        view._log_step(k, k * odd, rows(k), "optimal", None, wall)
    view._close_recording()
    assert _scalars(path, viz.CLOCK) == [100.2, 101.0, 104.3]
    from mrta.bench.view.latency import stamps_from_recording

    stamps = stamps_from_recording(path, viz.CLOCK)
    assert [w for _, w in stamps] == [100.2, 101.0, 104.3]
    np.testing.assert_allclose([t for t, _ in stamps], [0.0, 3 * odd, 5 * odd], atol=1e-9)


def test_live_recordings_send_once_a_second_a_finished_runs_at_the_sdks_pace(monkeypatch, scenario):
    from mrta.run.live import ProcessLog

    configs = []
    real = rerun.RecordingStream

    def spy(*args, **kwargs):
        configs.append(kwargs.get("batcher_config"))
        return real(*args, **kwargs)

    monkeypatch.setattr(rerun, "RecordingStream", spy)
    viz_sinks.open_recording(scenario=scenario, live=True)  # a launch's or an embedded run's live view
    ProcessLog([], None).close()  # a robot's or the learner's own entities
    viz_sinks.open_recording(scenario=scenario)  # a finished run's recording
    live_view, process, finished = configs
    for config in (live_view, process):  # one message per entity a second, not five (the viewer's budget)
        assert config.flush_tick.total_seconds() == viz_sinks.LIVE_FLUSH_TICK >= 1.0
    assert finished is None
