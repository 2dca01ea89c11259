"""A finished run's recording, column-wise with `send_columns` (fast): `write_trace_recording` writes the static
scene (mrta.run.viz) and every step of the trace (`send_trace`) to an .rrd file."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import rerun as rr

from mrta.run.viz import (
    ASSIGNMENT,
    ENERGY_SUM,
    HEADING_LENGTH,
    HEADINGS,
    MOVING_TASKS,
    ROBOTS,
    STATUS_ALLOCATION,
    STATUS_SOLVER,
    TIMELINE_STEP,
    TIMELINE_TIME,
    _color_table,
    _goal_table,
    _kind_arrow,
    _kind_radius,
    charge_path,
    energy_path,
    log_energy,
    log_static,
    specialization_path,
    trail_path,
    trail_strips,
)
from mrta.run.viz_sinks import close_recording, open_recording

TRAIL_ROWS = 200  # a finished run's trails are re-logged this many times (growing)
TRAIL_POINTS = 600  # at most this many points per trail row (decimated)


def _strips_array(strips):
    """Many 2-D line strips as one Arrow array (LineStrip2D's type), without a per-strip conversion."""
    import pyarrow as pa
    from rerun.components import LineStrip2DBatch
    from rerun.encodings import Vec2DBatch

    if isinstance(strips, np.ndarray):  # (K, L, 2): K strips of L points
        offsets = (np.arange(len(strips) + 1) * strips.shape[1]).astype(np.int32)
        flat = strips.reshape(-1, 2).astype(np.float32)
    else:
        offsets = np.concatenate([[0], np.cumsum([len(st) for st in strips])]).astype(np.int32)
        flat = np.concatenate(strips).astype(np.float32) if len(strips) else np.zeros((0, 2), np.float32)
    inner = Vec2DBatch(flat).as_arrow_array()
    return pa.ListArray.from_arrays(pa.array(offsets, type=pa.int32()), inner, type=LineStrip2DBatch._ARROW_DATATYPE)


def _per_robot(data: dict, robot_ids) -> tuple:
    """Step-major arrays (T, N) of every per-robot column; steps, times (T,)."""
    steps = np.unique(data["step"])
    T, N = len(steps), len(robot_ids)
    row_of = np.searchsorted(steps, data["step"])
    col_index = {rid: k for k, rid in enumerate(robot_ids)}
    col_of = np.array([col_index[r] for r in data["robot"]])
    out = {}
    for key, v in data.items():
        if key.startswith("_"):
            continue
        arr = np.empty((T, N), dtype=v.dtype) if v.dtype != object else np.full((T, N), "", dtype=object)
        if v.dtype != object:
            arr[:] = np.nan if np.issubdtype(v.dtype, np.floating) else 0
        arr[row_of, col_of] = v
        out[key] = arr
    t = np.zeros(T)
    t[row_of] = data["t"]
    return steps, t, out


def _time_columns(steps, t, idx=None) -> list:
    if idx is not None:
        steps, t = steps[idx], t[idx]
    return [
        rr.TimeColumn(TIMELINE_STEP, sequence=np.asarray(steps, dtype=np.int64)),
        rr.TimeColumn(TIMELINE_TIME, duration=np.asarray(t, dtype=np.float64)),
    ]


class _Run:
    """A finished run's per-robot columns, step-major (T, N), with each step's held task as a colour."""

    def __init__(self, scenario, data: dict):
        self.robot_ids = [r for r in scenario.robot_ids if np.any(data["robot"] == r)]
        self.task_ids = list(scenario.task_ids)
        self.tasks = scenario.task_set()
        self.steps, self.t, self.cols = _per_robot(data, self.robot_ids)
        self.T, self.N = self.cols["px"].shape
        self.times = _time_columns(self.steps, self.t)
        self.held = self.cols["task"]
        self.pos = np.stack([self.cols["px"], self.cols["py"]], axis=-1)  # (T, N, 2)
        self.kinds = (
            self.cols["kind"][0]
            if "kind" in self.cols
            else np.array(
                [next(r.kind for r in scenario.robots if r.id == rid) for rid in self.robot_ids], dtype=object
            )
        )
        # held task as an integer code: 0 = none, 1 + m = task_ids[m]
        colors = _color_table(self.task_ids)
        code_of = {tid: 1 + m for m, tid in enumerate(self.task_ids)}
        self.codes = np.vectorize(lambda h: code_of.get(h, 0), otypes=[np.int64])(self.held)
        palette = np.array([colors[""]] + [colors[tid] for tid in self.task_ids], dtype=np.uint32)
        self.palette_u32 = palette[:, 0] << 24 | palette[:, 1] << 16 | palette[:, 2] << 8 | palette[:, 3]
        self.rgba_u32 = self.palette_u32[self.codes]  # (T, N)


def send_trace(rec: rr.RecordingStream, scenario, data: dict) -> None:
    """All temporal content of a finished run (the dict of `load_trace`), with send_columns."""
    run = _Run(scenario, data)
    if run.T == 0:
        return
    _send_robots(rec, run)
    _send_goals(rec, run)
    _send_trails(rec, run)
    _send_series(rec, run)
    _send_status(rec, run)


def _send_robots(rec: rr.RecordingStream, run: _Run) -> None:
    """One point per robot per step, coloured by the held task; the unicycles' headings."""
    T, N = run.T, run.N
    radii = np.tile(np.array([_kind_radius(k) for k in run.kinds], dtype=np.float32), T)
    points = rr.Points2D.columns(positions=run.pos.reshape(-1, 2), colors=run.rgba_u32.reshape(-1), radii=radii)
    rec.send_columns(ROBOTS, indexes=run.times, columns=points.partition(np.full(T, N)))
    uni = np.flatnonzero([_kind_arrow(k) for k in run.kinds])
    if len(uni):
        theta = run.cols["theta"][:, uni]
        vec = HEADING_LENGTH * np.stack([np.cos(theta), np.sin(theta)], axis=-1)
        arrows = rr.Arrows2D.columns(
            origins=run.pos[:, uni].reshape(-1, 2), vectors=vec.reshape(-1, 2), colors=run.rgba_u32[:, uni].reshape(-1)
        )
        rec.send_columns(HEADINGS, indexes=run.times, columns=arrows.partition(np.full(T, len(uni))))


def _send_goals(rec: rr.RecordingStream, run: _Run) -> None:
    """Where each moving goal is at every step; the assignment lines robot -> its task's goal at that step."""
    goal_table = _goal_table(run.tasks, run.t)  # (T, 1 + M, 2)
    moving = [1 + m for m, task in enumerate(run.tasks) if task.moving]
    if moving:
        points = rr.Points2D.columns(positions=goal_table[:, moving].reshape(-1, 2))
        rec.send_columns(MOVING_TASKS, indexes=run.times, columns=points.partition(np.full(run.T, len(moving))))
    goal_at = np.take_along_axis(goal_table, run.codes[:, :, None], axis=1)  # (T, N, 2)
    has = (run.codes > 0) & np.all(np.isfinite(goal_at), axis=-1)
    segs = np.stack([run.pos, goal_at], axis=2)[has]  # (K, 2, 2), step-major
    lines = rr.LineStrips2D.columns(strips=_strips_array(segs), colors=run.rgba_u32[has])
    rec.send_columns(ASSIGNMENT, indexes=run.times, columns=lines.partition(has.sum(axis=1)))


def _send_trails(rec: rr.RecordingStream, run: _Run) -> None:
    """Trails growing over TRAIL_ROWS rows, decimated to TRAIL_POINTS, one strip per held-task interval."""
    T = run.T
    dec = np.arange(0, T, max(1, math.ceil(T / TRAIL_POINTS)))
    rows = np.unique(np.concatenate([np.arange(0, T, max(1, math.ceil(T / TRAIL_ROWS))), [T - 1]]))
    px, py = run.cols["px"], run.cols["py"]
    for k, rid in enumerate(run.robot_ids):
        strips, scolors, lengths, keep = [], [], [], []
        for r in rows:
            idx = dec[: np.searchsorted(dec, r, side="right")]
            if idx[-1] != r:
                idx = np.append(idx, r)
            st, sc = trail_strips(px[idx, k], py[idx, k], run.codes[idx, k], run.palette_u32)
            if not st:
                continue
            keep.append(r)
            strips += st
            scolors += sc
            lengths.append(len(st))
        if keep:
            lines = rr.LineStrips2D.columns(strips=_strips_array(strips), colors=np.asarray(scolors, dtype=np.uint32))
            indexes = _time_columns(run.steps, run.t, np.asarray(keep))
            rec.send_columns(trail_path(rid), indexes=indexes, columns=lines.partition(lengths))


def _send_series(rec: rr.RecordingStream, run: _Run) -> None:
    """Energies, the sum of their squares, and every specialization the trace has."""
    energy = run.cols["energy"]
    for k, rid in enumerate(run.robot_ids):
        scalars = rr.Scalars.columns(scalars=log_energy(energy[:, k]))
        rec.send_columns(energy_path(rid), indexes=run.times, columns=scalars)
        for tid in run.task_ids:
            if (key := f"s_{tid}") in run.cols:
                scalars = rr.Scalars.columns(scalars=run.cols[key][:, k])
                rec.send_columns(specialization_path(rid, tid), indexes=run.times, columns=scalars)
    sums = rr.Scalars.columns(scalars=log_energy(np.nansum(energy**2, axis=1)))
    rec.send_columns(ENERGY_SUM, indexes=run.times, columns=sums)
    for k, rid in enumerate(run.robot_ids if "charge" in run.cols else ()):  # a run with batteries
        rec.send_columns(
            charge_path(rid), indexes=run.times, columns=rr.Scalars.columns(scalars=run.cols["charge"][:, k])
        )


def _send_status(rec: rr.RecordingStream, run: _Run) -> None:
    """The solver's status when it changes; every reallocation."""
    steps, t, held = run.steps, run.t, run.held
    if "solver" in run.cols:
        status = run.cols["solver"][:, 0]
        ch = np.concatenate([[0], np.flatnonzero(status[1:] != status[:-1]) + 1])
        rec.send_columns(
            STATUS_SOLVER,
            indexes=_time_columns(steps, t, ch),
            columns=rr.TextLog.columns(
                text=[f"solver: {status[i]}" for i in ch],
                level=["INFO" if status[i] == "optimal" else "WARN" for i in ch],
            ),
        )
    ev_rows, ev_text = [], []
    for r in np.flatnonzero(np.any(held[1:] != held[:-1], axis=1)) + 1:
        for k, rid in enumerate(run.robot_ids):
            if held[r, k] != held[r - 1, k]:
                ev_rows.append(r)
                ev_text.append(f"{rid}: {held[r - 1, k] or 'none'} -> {held[r, k] or 'none'}")
    if ev_rows:
        rec.send_columns(
            STATUS_ALLOCATION,
            indexes=_time_columns(steps, t, np.asarray(ev_rows)),
            columns=rr.TextLog.columns(text=ev_text, level=["INFO"] * len(ev_text)),
        )


def write_trace_recording(scenario, data: dict, path, recording_id=None) -> Path:
    """The whole of a finished run as an .rrd file (static scene + send_columns); returns the path."""
    path = Path(path)
    rec = open_recording(recording_id=recording_id, save_path=path, scenario=scenario)
    try:
        log_static(rec, scenario)
        send_trace(rec, scenario, data)
    finally:
        close_recording(rec)
    return path
