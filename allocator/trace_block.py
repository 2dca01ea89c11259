"""One step's trace rows as columns (mrta.run.trace's columns): a 1000-robot step is a few arrays, not 1000 dicts.

`TraceBlock.rows()` gives the row dicts of the step (for a live view and tests), `from_row` a one-row block
of a row dict; mrta.run.trace.Trace keeps the blocks and makes its columns and trace.csv from them.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from mrta.allocator.decision import Decision
from mrta.allocator.rows import TeamTerms
from mrta.allocator.tasks import TaskSet
from mrta.sim.kinds import RobotModel
from mrta.sim.team_maps import groups

# The float columns of a row, in the trace's order (mrta.run.trace.BASE_COLUMNS).
FLOAT_COLUMNS = ("x", "y", "theta", "px", "py", "energy", "u1", "u2", "wx", "wy")


@dataclass
class TraceBlock:
    """The rows of step `step` at time `t`, one per robot: text columns as lists, floats as (N,) arrays, the
    specializations as s (N, len(task_ids)); charges: each robot's reading (None: none), or None for nobody."""

    step: int
    t: float
    solver: str
    robot: list[str]
    kind: list[str]
    task: list[str]
    floats: dict[str, np.ndarray]
    task_ids: list[str]
    s: np.ndarray
    charges: list[float | None] | None = None

    def __len__(self) -> int:
        return len(self.robot)

    @property
    def has_charge(self) -> bool:
        return self.charges is not None and any(c is not None for c in self.charges)

    def charge_column(self) -> np.ndarray:
        """(N,) the charges, nan where a robot has none."""
        cs = self.charges or [None] * len(self)
        return np.array([np.nan if c is None else c for c in cs], dtype=float)

    def rows(self) -> list[dict[str, Any]]:
        """The row dicts (mrta.run.trace's columns; "charge" only in the rows of robots with a reading)."""
        fl = {c: self.floats[c].tolist() for c in FLOAT_COLUMNS}
        s_keys, s_l = [f"s_{tid}" for tid in self.task_ids], self.s.tolist()
        out = []
        for i, rid in enumerate(self.robot):
            row = {"step": self.step, "t": self.t, "robot": rid, "kind": self.kind[i]}
            row.update((c, fl[c][i]) for c in FLOAT_COLUMNS[:5])
            row.update(task=self.task[i], energy=fl["energy"][i])
            row.update((c, fl[c][i]) for c in FLOAT_COLUMNS[6:])
            row["solver"] = self.solver
            if self.charges is not None and self.charges[i] is not None:
                row["charge"] = self.charges[i]
            row.update(zip(s_keys, s_l[i]))
            out.append(row)
        return out

    @classmethod
    def from_row(cls, row: dict[str, Any]) -> TraceBlock:
        """The one-row block of a row dict (the trace's columns)."""
        tids = [k[2:] for k in row if k.startswith("s_")]
        return cls(
            row["step"],
            row["t"],
            row["solver"],
            [row["robot"]],
            [row["kind"]],
            [row["task"]],
            {c: np.array([row[c]], dtype=float) for c in FLOAT_COLUMNS},
            tids,
            np.array([[row[f"s_{t}"] for t in tids]], dtype=float).reshape(1, len(tids)),
            [float(row["charge"])] if "charge" in row else None,
        )


def trace_block(
    k: int,
    t: float,
    ids: Sequence[str],
    models: Sequence[RobotModel],
    states: Sequence[np.ndarray],
    decision: Decision,
    u_safe: np.ndarray,
    tasks: TaskSet,
    charges: Sequence[float | None] | None = None,
) -> TraceBlock:
    """The trace rows of one step (docs/method.md sec. 10, mrta/run/trace.py); energy is V of the held task at t;
    `charges` (J) the robots' battery readings (None: none)."""
    task_ids = list(decision.task_ids or tasks.ids)  # the step's own columns (the task set may change after it)
    n = len(ids)
    if decision.points is not None and decision.h is not None:  # the step's own points and task values
        points, h = decision.points, decision.h
    else:
        points = TeamTerms.of(models, states).points
        h = tasks.values(points, t)[0]
    points, h = np.asarray(points, dtype=float).reshape(n, 2), _by_robot(h, n, len(task_ids))
    top = np.asarray(decision.top, dtype=int).reshape(n)
    held = top >= 0
    energy = np.zeros(n)
    energy[held] = -h[np.flatnonzero(held), top[held]]  # TaskSet.energies, from the team's one evaluation
    xl = [x.tolist() if isinstance(x, np.ndarray) else [float(v) for v in x] for x in states]
    u = np.asarray(u_safe, dtype=float).reshape(n, 2)
    w = np.asarray(decision.w, dtype=float).reshape(n, 2)
    floats = {
        "x": np.array([x[0] for x in xl], dtype=float),
        "y": np.array([x[1] for x in xl], dtype=float),
        "theta": _headings(models, xl),
        "px": points[:, 0],
        "py": points[:, 1],
        "energy": energy,
        "u1": u[:, 0],
        "u2": u[:, 1],
        "wx": w[:, 0],
        "wy": w[:, 1],
    }
    s = _by_robot(decision.s, n, len(task_ids))
    s_ids = task_ids[: s.shape[1]]  # as zip(s_keys, s_i): a row has the s of both the step's tasks and s' columns
    return TraceBlock(
        k,
        t,
        decision.status,
        list(ids),
        [m.kind for m in models],
        [task_ids[m] if m >= 0 else "" for m in top.tolist()],
        floats,
        s_ids,
        s[:, : len(s_ids)],
        [None if c is None else float(c) for c in charges] if charges is not None else None,
    )


def _by_robot(a: Any, n: int, m: int) -> np.ndarray:
    """a as a float array of n rows (a team of none: (0, m))."""
    a = np.asarray(a, dtype=float)
    return a.reshape(n, a.size // n) if n else np.zeros((0, m))


def _headings(models: Sequence[RobotModel], xl: Sequence[Sequence[float]]) -> np.ndarray:
    """(N,) every robot's heading (mrta.sim.kinds.heading: 0 for a kind without one), a kind at a time."""
    out = np.zeros(len(models))
    for g in groups(models):
        k = g.model.heading_index
        if k is not None:
            out[g.idx] = [float(xl[i][k]) for i in g.idx.tolist()]
    return out
