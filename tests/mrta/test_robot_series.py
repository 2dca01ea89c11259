"""mrta.run.trace.robot_series (one cached sort of the trace) against a plain walk over the rows."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from mrta.run.trace import robot_series


def _data(rows):
    return {
        "robot": np.array([r[0] for r in rows], dtype=object),
        "step": np.array([r[1] for r in rows], dtype=int),
        "x": np.array([r[2] for r in rows], dtype=float),
        "_tasks": ["t1"],
    }


@settings(max_examples=80, deadline=None)
@given(robots=st.integers(1, 6), steps=st.integers(1, 12), seed=st.integers(0, 2**32 - 1), leave=st.floats(0, 0.5))
def test_each_robots_rows_in_step_order(robots, steps, seed, leave):
    """Rows shuffled, some missing, a step repeated for one robot (kept in the trace's order): every robot's
    rows are the ones a walk over the trace finds, sorted by step, stably; an unknown robot has none."""
    rng = np.random.default_rng(seed)
    rows = [(f"r{i}", k, float(rng.normal())) for k in range(steps) for i in range(robots) if rng.random() >= leave]
    rows.append(("r0", 0, 99.0))
    rng.shuffle(rows)
    data = _data(rows)
    for rid in [f"r{i}" for i in range(robots)] + ["nobody"]:
        mine = sorted((r for r in rows if r[0] == rid), key=lambda r: r[1])  # sorted() is stable
        rs = robot_series(data, rid)
        assert set(rs) == {"robot", "step", "x"}
        assert rs["step"].tolist() == [r[1] for r in mine]
        assert rs["x"].tolist() == [r[2] for r in mine]


def test_a_changed_trace_is_sorted_again():
    """The sort is kept with the columns it was made from: new columns are sorted afresh, the dict is unchanged."""
    data = _data([("a", 1, 1.0), ("b", 0, 2.0), ("a", 0, 3.0)])
    assert robot_series(data, "a")["x"].tolist() == [3.0, 1.0]
    assert set(data) == {"robot", "step", "x", "_tasks"}
    data.update(_data([("b", 0, 5.0), ("a", 0, 6.0)]))
    assert robot_series(data, "a")["x"].tolist() == [6.0]
    assert robot_series(data, "b")["x"].tolist() == [5.0]
