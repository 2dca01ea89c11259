"""summary.json's holders (mrta.run.mission.holder_intervals) against a plain walk over each robot's rows."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from mrta.run.mission import holder_intervals


def walk(rows):
    """The reference: each robot's rows in step order, a run wherever its task changes (no numpy)."""
    out: dict = {}
    for rid in sorted({r[0] for r in rows}):
        mine = sorted((r for r in rows if r[0] == rid), key=lambda r: r[1])
        start = 0
        for k in range(1, len(mine) + 1):
            if k == len(mine) or mine[k][2] != mine[start][2]:
                if mine[start][2]:
                    out.setdefault(mine[start][2], []).append([rid, mine[start][3], mine[k - 1][3]])
                start = k
    return {tid: sorted(v, key=lambda h: (h[1], h[0])) for tid, v in out.items()}


@settings(max_examples=80, deadline=None)
@given(
    robots=st.integers(1, 6),
    steps=st.integers(1, 12),
    seed=st.integers(0, 2**32 - 1),
    leave=st.floats(0.0, 0.5),
)
def test_holders_are_each_robots_runs_of_one_task(robots, steps, seed, leave):
    """Robots holding random tasks ("" for none) over random steps, some rows missing (a robot that left or
    joined), rows shuffled: the runs per task in order of start, as the plain walk finds them."""
    rng = np.random.default_rng(seed)
    rows = [
        (f"r{i}", k, str(rng.choice(["", "t1", "t2", "t3"])), round(0.033 * k, 6))
        for k in range(steps)
        for i in range(robots)
        if rng.random() >= leave
    ]
    rng.shuffle(rows)
    data = {
        "robot": np.array([r[0] for r in rows], dtype=object),
        "step": np.array([r[1] for r in rows], dtype=int),
        "task": np.array([r[2] for r in rows], dtype=object),
        "t": np.array([r[3] for r in rows], dtype=float),
    }
    assert holder_intervals(data) == walk(rows)


def test_no_rows_no_holders():
    empty = {"robot": np.array([], dtype=object), "step": np.array([], dtype=int), "task": np.array([], dtype=object)}
    assert holder_intervals({**empty, "t": np.array([])}) == {}
