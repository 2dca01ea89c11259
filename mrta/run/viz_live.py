"""The team's steps logged live, one control step at a time (`log_step`), with a volume that stays flat
over a run: trails decimated and bounded, plot values batched (`flush_live`). Paths: mrta.run.viz.
"""

from __future__ import annotations

import weakref
from collections import deque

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
    specialization_path,
    trail_path,
    trail_strips,
)

# The live view's volume stays flat over a run, so a browser's viewer keeps up with a 16-robot team:
LIVE_TRAIL_EVERY = 15  # steps between live trail updates (0.5 s at 30 Hz)
LIVE_TRAIL_STRIDE = 6  # live trails keep every 6th point ...
LIVE_TRAIL_POINTS = 150  # ... the last 150 of them (30 s at 30 Hz): each update is bounded, never the whole path
LIVE_SERIES_EVERY = 15  # steps of energies and specializations sent together, one message per plot line

_LIVE_TRAILS: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def _log_trails(rec: rr.RecordingStream, state: dict, robot_ids, px, py, held: list, colors: dict) -> None:
    """The trails, kept per recording (decimated, the last LIVE_TRAIL_POINTS), re-logged every LIVE_TRAIL_EVERY
    steps."""
    if state["n"] % LIVE_TRAIL_STRIDE == 0 or state["n"] == 0:
        for i, rid in enumerate(robot_ids):
            state["paths"].setdefault(rid, deque(maxlen=LIVE_TRAIL_POINTS)).append((px[i], py[i]))
            state["held"].setdefault(rid, deque(maxlen=LIVE_TRAIL_POINTS)).append(held[i])
    if state["n"] % LIVE_TRAIL_EVERY == 0:
        for rid in robot_ids:
            path = np.asarray(state["paths"][rid])
            strips, cols = trail_strips(path[:, 0], path[:, 1], np.array(state["held"][rid], dtype=object), colors)
            if strips:
                rec.log(trail_path(rid), rr.LineStrips2D(strips, colors=cols))


def _add_series(series: dict, step, t, robot_ids, task_ids, held, energies, s, focus, charges) -> None:
    """The step's plot values, kept until `flush_live` sends them: energies, specializations, charges."""
    for i, rid in enumerate(robot_ids):
        series.setdefault(energy_path(rid), []).append((step, t, float(log_energy(energies[i]))))
        for j, tid in enumerate(task_ids):
            if rid == focus or tid == held[i]:
                series.setdefault(specialization_path(rid, tid), []).append((step, t, float(s[i, j])))
    series.setdefault(ENERGY_SUM, []).append((step, t, float(log_energy(np.sum(energies**2)))))
    for rid, charge in zip(robot_ids, charges if charges is not None else ()):
        if np.isfinite(charge):
            series.setdefault(charge_path(rid), []).append((step, t, float(charge)))


def log_step(
    rec: rr.RecordingStream,
    step: int,
    t: float,
    robot_ids,
    kinds,
    px,
    py,
    theta,
    task_ids_held,
    energies,
    s,
    tasks,
    solver=None,
    focus=None,
    charges=None,
) -> None:
    """One control step at time t: robots, headings, moving goals, assignment lines, trails, energies, specializations.

    tasks: the scenario's TaskSet (mrta.allocator.tasks), whose goals are drawn where they are at t. The
    specializations: every task's for the focus robot, the held task's for the others (a 16 x 8 team's 128
    lines would cost the viewer more than they show). charges: each robot's battery charge (J, nan: none), or None.
    """
    rec.set_time(TIMELINE_STEP, sequence=int(step))
    rec.set_time(TIMELINE_TIME, duration=float(t))
    task_ids = list(tasks.ids)
    colors = _color_table(task_ids)
    px, py, theta = (np.asarray(v, dtype=float) for v in (px, py, theta))
    held = ["" if h is None else str(h) for h in task_ids_held]
    energies = np.asarray(energies, dtype=float)
    s = np.asarray(s, dtype=float).reshape(len(robot_ids), len(task_ids))
    marks = _goal_table(tasks, [t])[0, 1:]
    goal_of = {tid: tuple(map(float, g)) for tid, g in zip(task_ids, marks) if np.all(np.isfinite(g))}
    moving = [m for m, task in enumerate(tasks) if task.moving and np.all(np.isfinite(marks[m]))]
    if moving:
        rec.log(MOVING_TASKS, rr.Points2D(marks[moving]))
    pos = np.column_stack([px, py])
    state = _LIVE_TRAILS.setdefault(rec, {"n": 0, "paths": {}, "held": {}, "series": {}, "ids": None})
    if state.get("ids") != (ids := tuple(robot_ids)):  # names and sizes once per team, not every step
        state["ids"] = ids
        rec.log(
            ROBOTS,
            rr.Points2D.from_fields(
                labels=list(ids), radii=[_kind_radius(k) for k in kinds], show_labels=True, draw_order=10.0
            ),
            static=True,
        )
    rec.log(ROBOTS, rr.Points2D.from_fields(positions=pos, colors=[colors.get(h, colors[""]) for h in held]))
    uni = [i for i, k in enumerate(kinds) if _kind_arrow(k)]
    if uni:
        vec = HEADING_LENGTH * np.column_stack([np.cos(theta[uni]), np.sin(theta[uni])])
        rec.log(
            HEADINGS, rr.Arrows2D(origins=pos[uni], vectors=vec, colors=[colors.get(held[i], colors[""]) for i in uni])
        )
    lines = [(pos[i], goal_of[h]) for i, h in enumerate(held) if h in goal_of]
    rec.log(
        ASSIGNMENT,
        rr.LineStrips2D([list(map(tuple, (p, g))) for p, g in lines], colors=[colors[h] for h in held if h in goal_of]),
    )
    _log_trails(rec, state, robot_ids, px, py, held, colors)
    _add_series(state["series"], step, t, robot_ids, task_ids, held, energies, s, focus, charges)
    state["n"] += 1
    if state["n"] % LIVE_SERIES_EVERY == 0:
        flush_live(rec)
    if solver is not None:
        last = state.get("solver")
        if solver != last:
            rec.log(STATUS_SOLVER, rr.TextLog(f"solver: {solver}", level="INFO" if solver == "optimal" else "WARN"))
            state["solver"] = solver
    prev = state.get("prev_held")
    if prev is not None:
        for rid, a, b in zip(robot_ids, prev, held):
            if a != b:
                rec.log(STATUS_ALLOCATION, rr.TextLog(f"{rid}: {a or 'none'} -> {b or 'none'}", level="INFO"))
    state["prev_held"] = held


def flush_live(rec: rr.RecordingStream) -> None:
    """Send the live plot values not sent yet, one send_columns per plot line (log_step batches them)."""
    state = _LIVE_TRAILS.get(rec)
    if not state:
        return
    for path, rows in state["series"].items():
        if rows:
            steps, times, values = zip(*rows)
            rec.send_columns(
                path,
                indexes=[
                    rr.TimeColumn(TIMELINE_STEP, sequence=np.asarray(steps, dtype=np.int64)),
                    rr.TimeColumn(TIMELINE_TIME, duration=np.asarray(times, dtype=np.float64)),
                ],
                columns=rr.Scalars.columns(scalars=np.asarray(values, dtype=np.float64)),
            )
            rows.clear()
