"""trace.csv (docs/method.md sec. 10): one row per control step and robot; writing and reading it back.

Columns: step, t, robot, kind, x, y, theta, px, py, task, energy, u1, u2, wx, wy, solver, s_<task id>...
- x, y, theta: the body's state (theta: its kind's heading, 0 for a kind without one such as the
  single integrator); px, py: its output point;
- task: the id of the robot's alpha_i = 1 task ("" when it has none: infeasible fallback);
- energy: ||p - goal_task||^2 for that task, its goal where it is at t for a moving one (track), in
  general the task kind's V = -h at (p, t) (0 when it has none);
- u1, u2: the input applied after the safety filter, in the body's own units ([v, omega] for a
  unicycle, [vx, vy] for a single integrator); wx, wy: the MIQP's output-point velocity;
- solver: the MIQP status that step; charge: the robot's battery charge (J) as the step read it, a
  column only in runs with batteries (docs/method.md sec. 13), nan for a robot without one; s_<task>: the robot's specialization for each task
  at that step, before this step's update: one column for every task the run ever had, in order
  of addition, `nan` in the rows of steps where that task was not active (added later, or done or
  cancelled: docs/missions.md). A run whose tasks never change has exactly its tasks' columns.
"""

from __future__ import annotations

import csv
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from mrta.allocator.trace_block import FLOAT_COLUMNS, TraceBlock

BASE_COLUMNS = [
    "step",
    "t",
    "robot",
    "kind",
    "x",
    "y",
    "theta",
    "px",
    "py",
    "task",
    "energy",
    "u1",
    "u2",
    "wx",
    "wy",
    "solver",
]
TEXT_COLUMNS = {"robot", "kind", "task", "solver"}
INT_COLUMNS = {"step"}


def columns(task_ids, charge: bool = False) -> list:
    return BASE_COLUMNS + (["charge"] if charge else []) + [f"s_{t}" for t in task_ids]


@dataclass
class Trace:
    """An in-memory trace: the steps' rows as column blocks (mrta.allocator.trace_block), written once at the end."""

    task_ids: list
    blocks: list = field(default_factory=list)
    _arrays: dict | None = field(default=None, init=False, repr=False, compare=False)
    _n: int = field(default=0, init=False, repr=False, compare=False)  # rows so far
    charge: bool = False  # a row had a battery charge: the trace has the charge column

    def __post_init__(self):
        self.task_ids = list(self.task_ids)

    def add_block(self, block: TraceBlock) -> None:
        """A step's rows; an s_<task> column not seen before (a task added while the team runs) is added to the
        trace, NaN in the rows where that task was not active."""
        self.blocks.append(block)
        self._n += len(block)
        if block.task_ids != self.task_ids:
            known = set(self.task_ids)
            self.task_ids.extend(t for t in block.task_ids if t not in known)
        self.charge = self.charge or block.has_charge

    def add(self, row: dict) -> None:
        """One row dict (the trace's columns)."""
        self.add_block(TraceBlock.from_row(row))

    @property
    def rows(self) -> list:
        """The row dicts (slow for a large team: tests and small runs)."""
        return [row for b in self.blocks for row in b.rows()]

    def _columns(self) -> dict:
        """{column: a list (text, step, t) or a float array over every row}, in columns(task_ids, charge)."""
        bs = self.blocks
        out: dict[str, Any] = {}
        for c in ("robot", "kind", "task"):
            out[c] = [v for b in bs for v in getattr(b, c)]
        for c in ("step", "t", "solver"):
            out[c] = [v for b in bs for v in [getattr(b, c)] * len(b)]
        for c in FLOAT_COLUMNS:
            out[c] = np.concatenate([b.floats[c] for b in bs]) if bs else np.zeros(0)
        if self.charge:
            out["charge"] = np.concatenate([b.charge_column() for b in bs])
        for tid in self.task_ids:
            out[f"s_{tid}"] = np.concatenate([_s_column(b, tid) for b in bs]) if bs else np.zeros(0)
        return {c: out[c] for c in columns(self.task_ids, self.charge)}

    def write(self, path: Path) -> None:
        cols = self._columns()
        # csv writes a Python float as repr(float), which round-trips exactly (the lock-step equivalence test
        # compares to 1e-9); tolist gives Python floats, numpy scalars never reach the writer
        lists = [v.tolist() if isinstance(v, np.ndarray) else v for v in cols.values()]
        with open(path, "w", newline="", encoding="utf-8") as fh:
            writer = csv.writer(fh)
            writer.writerow(list(cols))
            writer.writerows(zip(*lists))

    def arrays(self) -> dict:
        """The same dict load_trace returns (built once; the plots, the recording and the summary share it)."""
        if self._arrays is None or len(self._arrays["step"]) != self._n:
            cols = self._columns()
            self._arrays = {
                c: np.array(v, dtype=object if c in TEXT_COLUMNS else int if c in INT_COLUMNS else float)
                for c, v in cols.items()
            }
            self._arrays["_tasks"] = list(self.task_ids)
        return self._arrays


def _s_column(block: TraceBlock, tid: str) -> np.ndarray:
    if tid in block.task_ids:
        return block.s[:, block.task_ids.index(tid)]
    return np.full(len(block), np.nan)


def _to_arrays(rows, cols) -> dict:
    out = {}
    nan = float("nan")
    for c in cols:
        vals = [r.get(c, nan) for r in rows]
        if c in TEXT_COLUMNS:
            out[c] = np.array(vals, dtype=object)
        elif c in INT_COLUMNS:
            out[c] = np.array(vals, dtype=int)
        else:
            out[c] = np.array(vals, dtype=float)
    return out


def load_trace(path) -> dict:
    """trace.csv -> {column: numpy array}; task ids under the key '_tasks'."""
    with open(path, newline="", encoding="utf-8") as fh:
        reader = csv.DictReader(fh)
        rows = list(reader)
        cols = reader.fieldnames or []
    data = _to_arrays(
        [
            {c: (r[c] if c in TEXT_COLUMNS else (int(r[c]) if c in INT_COLUMNS else float(r[c]))) for c in cols}
            for r in rows
        ],
        cols,
    )
    data["_tasks"] = [c[2:] for c in cols if c.startswith("s_")]
    return data


def held_specialization(data: dict) -> np.ndarray:
    """Per row, the robot's specialization for the task it holds (NaN where it holds none)."""
    s = np.full(len(data["step"]), np.nan)
    for tid in data.get("_tasks", []):
        mask = data["task"] == tid
        s[mask] = data[f"s_{tid}"][mask]
    return s


def energy_sum_series(data: dict, counted_only: bool = False):
    """(t, sum over robots of energy^2) per step: the paper's 'sum of squared task energies'.

    counted_only: only robots whose specialization for their task is > 0, i.e.
    those that count towards the task distribution (a robot at s = 0 everywhere
    still holds some task, but the team no longer relies on it).
    """
    steps = data["step"]
    uniq, inverse = np.unique(steps, return_inverse=True)
    total = np.zeros(len(uniq))
    weight = (np.nan_to_num(held_specialization(data)) > 0) if counted_only else 1.0
    np.add.at(total, inverse, weight * data["energy"] ** 2)
    t = np.zeros(len(uniq))
    t[inverse] = data["t"]
    return t, total


_ROBOT_ROWS: list = []  # the last few (robot column, step column, index) robot_rows made


def robot_rows(data: dict) -> dict:
    """{robot id: its row numbers in step order}: one stable sort of the trace, kept (with the columns it was
    made from) for the next call, so that a pass over every robot of a 1000-robot run reads the rows once."""
    robot, step = data["robot"], data["step"]
    for r, k, index in _ROBOT_ROWS:
        if r is robot and k is step:
            return index
    names, code = np.unique(np.asarray(robot).astype(str), return_inverse=True)
    order = np.lexsort((step, code))  # stable: rows of one step keep their order
    ends = np.searchsorted(code[order], np.arange(len(names) + 1))
    index = {str(n): order[a:b] for n, a, b in zip(names, ends[:-1].tolist(), ends[1:].tolist())}
    _ROBOT_ROWS[:] = [(robot, step, index), *_ROBOT_ROWS[:3]]
    return index


def robot_series(data: dict, robot: str) -> dict:
    """The rows of one robot, in step order."""
    rows = robot_rows(data).get(robot, np.zeros(0, dtype=int))
    return {k: v[rows] for k, v in data.items() if not k.startswith("_")}


def own_task_specialization(data: dict, robot: str):
    """(t, s of the robot for the task it holds at each step); NaN where it holds none."""
    rs = robot_series(data, robot)
    return rs["t"], held_specialization(dict(rs, _tasks=data.get("_tasks", [])))
