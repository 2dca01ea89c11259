"""mrta.bench.view.latency: a stamp's latency is the first moment the viewer showed its run time, minus its wall
clock; checked against a brute-force reference over seeded families, and on the degenerate cases."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mrta.bench.view.latency import TARGET_S, figures, latencies, percentile, shown_times

times = st.floats(0.0, 100.0, allow_nan=False)
stamps_st = st.lists(st.tuples(times, st.floats(1e9, 1e9 + 100.0)), max_size=12)
shown_st = st.lists(st.tuples(st.floats(1e9, 1e9 + 200.0), times), max_size=15)


def reference(stamps, shown):
    """Scan the updates in arrival order for each stamp (no running maximum, no bisection)."""
    out = []
    for t, w in stamps:
        first = next((b for b, s in shown if s >= t), None)
        out.append(None if first is None else first - w)
    return out


@settings(max_examples=60, deadline=None)
@given(stamps_st, shown_st)
def test_latencies_match_the_brute_force_scan(stamps, shown):
    assert latencies(stamps, shown) == reference(stamps, shown)


def test_a_view_that_jumps_back_does_not_show_later_times_early():
    # The view showed 5 s at b=10, went back to 1 s (a user scrolled), showed 6 s at b=20: 5.5 s shown at 20.
    shown = [(10.0, 5.0), (12.0, 1.0), (20.0, 6.0)]
    assert latencies([(5.5, 3.0), (1.0, 0.0)], shown) == [17.0, 10.0]


def test_nothing_shown_means_every_stamp_unseen():
    assert latencies([(1.0, 0.0), (2.0, 1.0)], []) == [None, None]
    fig = figures([(1.0, 100.0), (2.0, 101.0)], [], 99.0, 110.0)
    assert fig["unseen"] == 2 and fig["max_s"] == 10.0 and not fig["pass"]


def test_figures_count_only_the_watched_window_and_judge_the_target():
    stamps = [(float(k), 1000.0 + k) for k in range(10)]
    fast = [(1000.0 + k + 0.25, float(k)) for k in range(10)]
    fig = figures(stamps, fast, 1002.0, 1007.0)
    assert fig["stamps"] == 6 and fig["unseen"] == 0
    assert math.isclose(fig["max_s"], 0.25) and fig["pass"]
    slow = [(b + TARGET_S, s) for b, s in fast]
    assert not figures(stamps, slow, 1002.0, 1007.0)["pass"]
    assert not figures(stamps, fast, 2000.0, 3000.0)["pass"]  # nothing measured is no pass


@settings(max_examples=60, deadline=None)
@given(st.lists(st.floats(-1e6, 1e6, allow_nan=False), min_size=1, max_size=50), st.floats(0.0, 1.0))
def test_percentile_is_numpys_linear_one(values, q):
    assert math.isclose(percentile(values, q), float(np.percentile(values, 100 * q)), rel_tol=1e-9, abs_tol=1e-6)


def test_shown_times_reads_the_viewers_time_updates_only():
    events = [
        [1000, {"type": "recording_open"}],
        [2000, {"type": "timeline_change", "timeline": "sim_time", "time": 5e8}],
        [3000, {"type": "time_update", "time": 2e9}],
        [4000, {"type": "time_update", "time": "junk"}],
        [5000, "not an event"],
    ]
    assert shown_times(events) == [(2.0, 0.5), (3.0, 2.0)]


def test_a_view_ahead_of_the_stamps_is_no_pass():
    # the view showed 5 s of run time (another process's) before the team logged its 5 s stamp at wall 110
    stamps = [(5.0, 110.0)]
    fig = figures(stamps, [(100.0, 6.0)], 100.0, 120.0)
    assert fig["ahead"] == 1 and not fig["pass"]
    assert figures(stamps, [(110.5, 6.0)], 100.0, 120.0)["pass"]


def test_a_replay_regroups_rows_per_entity_and_tick_in_time_order_and_keeps_every_row(tmp_path):
    """mrta.bench.view.replay: a recording logged slowly (a chunk per row) is sent as a real-time run's SDK would
    send it, one chunk per entity per tick, static first, every row kept; the recording's own stamps left out."""
    rr = pytest.importorskip("rerun")
    from rerun.chunk import RrdReader

    from mrta.bench.view.replay import rebatch, schedule

    rec = rr.RecordingStream("mrta")
    rec.save(str(tmp_path / "slow.rrd"))
    rec.log("a", rr.Points2D([(0, 0)]), static=True)
    for k in range(20):  # 0.05 s apart: four rows a 0.2 s tick
        rec.set_time("sim_time", duration=0.05 * k)
        rec.log("a", rr.Points2D([(k, 0)]))
        rec.log("b", rr.Scalars(float(k)))
        rec.log("clock/wall", rr.Scalars(1e9 + k))
        rec.flush()  # a chunk per row
    rec.disconnect()
    plan = schedule(RrdReader(str(tmp_path / "slow.rrd")).stream().to_chunks(), "sim_time", "clock/wall")
    assert all(c.entity_path != "/clock/wall" for _, c in plan)
    out = rebatch(plan, 0.2)
    temporal = [(at, c) for at, c in out if math.isfinite(at)]
    assert out[0][1].is_static and len(temporal) == 2 * 5  # two entities, five ticks
    assert [at for at, _ in out] == sorted(at for at, _ in out)
    rows = {e: sum(c.num_rows for _, c in temporal if c.entity_path == e) for e in ("/a", "/b")}
    assert rows == {"/a": 20, "/b": 20}
    values = [
        v[0] for _, c in temporal if c.entity_path == "/b" for v in c.to_record_batch()["Scalars:scalars"].to_pylist()
    ]
    assert sorted(values) == [float(k) for k in range(20)]
