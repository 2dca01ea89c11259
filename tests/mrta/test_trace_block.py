"""trace.csv from column blocks (mrta.allocator.trace_block, mrta.run.trace.Trace) against a plain writer of the
row dicts: tasks that come and go between steps, robots with and without a battery reading, teams of none."""

from __future__ import annotations

import csv
import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from mrta.allocator.trace_block import FLOAT_COLUMNS, TraceBlock
from mrta.run.trace import Trace, columns, load_trace

TASKS = ["t1", "t2", "t3"]


def _block(rng, k: int) -> TraceBlock:
    n = int(rng.integers(0, 5))
    tids = [t for t in TASKS if rng.random() < 0.7]
    charges = (
        None if rng.random() < 0.5 else [None if rng.random() < 0.3 else float(rng.uniform(0, 60)) for _ in range(n)]
    )
    return TraceBlock(
        k,
        k / 30,
        str(rng.choice(["optimal", "infeasible"])),
        [f"r{i}" for i in range(n)],
        [str(rng.choice(["unicycle", "single_integrator"])) for _ in range(n)],
        [str(rng.choice([""] + tids)) for _ in range(n)],
        {c: rng.normal(size=n) * 10.0 ** rng.integers(-12, 12) for c in FLOAT_COLUMNS},
        tids,
        rng.uniform(0, 1, (n, len(tids))),
        charges,
    )


def _plain(rows, task_ids, charge) -> list[list[str]]:
    """The reference: each row dict's value in each column (nan where the row has none), as csv writes it."""
    cols = columns(task_ids, charge)
    return [cols] + [[str(r.get(c, math.nan)) for c in cols] for r in rows]


@settings(max_examples=60, deadline=None)
@given(steps=st.integers(0, 6), seed=st.integers(0, 2**32 - 1))
def test_written_trace_is_the_rows_written_one_by_one(tmp_path_factory, steps, seed):
    rng = np.random.default_rng(seed)
    blocks = [_block(rng, k) for k in range(steps)]
    tr = Trace(["t2"])
    for b in blocks:
        tr.add_block(b)
    rows = [r for b in blocks for r in b.rows()]
    seen = ["t2"] + [t for b in blocks for t in b.task_ids]
    task_ids = list(dict.fromkeys(seen))  # in order of first appearance
    charge = any("charge" in r for r in rows)
    assert (tr.task_ids, tr.charge) == (task_ids, charge)
    path = tmp_path_factory.mktemp("trace") / "trace.csv"
    tr.write(path)
    with open(path, newline="", encoding="utf-8") as fh:
        assert list(csv.reader(fh)) == _plain(rows, task_ids, charge)
    back, mine = load_trace(path), tr.arrays()
    assert set(back) == set(mine) and back["_tasks"] == mine["_tasks"]
    for c, v in ((c, v) for c, v in back.items() if c != "_tasks"):
        assert np.array_equal(v, mine[c], equal_nan=v.dtype.kind == "f"), c


def test_a_row_dict_round_trips():
    row = {"step": 3, "t": 0.1, "robot": "a", "kind": "unicycle"}
    row.update({c: 0.5 + i for i, c in enumerate(FLOAT_COLUMNS[:5])})
    row.update(task="t1", energy=2.5, u1=0.1, u2=-0.2, wx=0.3, wy=-0.4, solver="optimal", charge=12.0)
    row.update(s_t1=0.25, s_t2=1.0)
    assert TraceBlock.from_row(row).rows() == [row]
    tr = Trace(["t1"])
    tr.add(row)
    assert tr.rows == [row] and tr.task_ids == ["t1", "t2"] and tr.charge
