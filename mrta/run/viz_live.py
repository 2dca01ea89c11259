"""The team's steps logged live, one control step at a time (`log_step`), with a volume a browser's viewer keeps
up with (docs/performance.md sec. 14): a few entities whatever the team's size (the robots, their headings and
assignment lines in one, logged in one call: one message per flush; all robots' trails in one; each plot one entity
with a line per robot), poses at 10 Hz, plot values at 5 Hz sent in batches (`flush_live`). A run's
every step is in its trace-based recording (mrta.run.viz_trace). Paths: mrta.run.viz.
"""

from __future__ import annotations

import weakref
from collections import deque

import numpy as np
import rerun as rr

from mrta.run.viz import (
    ENERGY_SUM,
    HEADING_LENGTH,
    LIVE_CHARGE,
    LIVE_ENERGY,
    LIVE_HELD,
    MOVING_TASKS,
    ROBOTS,
    STATUS_ALLOCATION,
    STATUS_SOLVER,
    TIMELINE_STEP,
    TIMELINE_TIME,
    TRAILS,
    _color_table,
    _goal_table,
    _kind_arrow,
    _kind_radius,
    _robot_color,
    live_focus_path,
    log_energy,
    trail_strips,
)

# The viewer ingests ~10 ms of messages per frame it draws (Rerun's web viewer), and a software-rendered tab draws
# about one frame a second: what it is sent per second is counted in messages (one per entity per batch).
LIVE_POSE_EVERY = 3  # steps between robots / headings / assignment updates (10 Hz at 30 Hz)
LIVE_TRAIL_EVERY = 30  # steps between trail updates (1 s), every robot's in one message ...
LIVE_TRAIL_STRIDE = 6  # ... keeping every 6th point ...
LIVE_TRAIL_POINTS = 150  # ... the last 150 of them (30 s at 30 Hz): each update is bounded, never the whole path
LIVE_SERIES_STRIDE = 6  # steps between plot values (5 Hz) ...
LIVE_SERIES_EVERY = 30  # ... sent together every 30 steps (1 s), one message per plot

_LIVE_TRAILS: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def _log_trails(rec: rr.RecordingStream, state: dict, robot_ids, px, py, held: list, colors: dict) -> None:
    """The trails, kept per recording (decimated, the last LIVE_TRAIL_POINTS), every robot's in one message every
    LIVE_TRAIL_EVERY steps."""
    if state["n"] % LIVE_TRAIL_STRIDE == 0:
        for i, rid in enumerate(robot_ids):
            state["paths"].setdefault(rid, deque(maxlen=LIVE_TRAIL_POINTS)).append((px[i], py[i]))
            state["held"].setdefault(rid, deque(maxlen=LIVE_TRAIL_POINTS)).append(held[i])
    if state["n"] % LIVE_TRAIL_EVERY == 0:
        strips, cols = [], []
        for rid in robot_ids:
            path = np.asarray(state["paths"][rid])
            more = trail_strips(path[:, 0], path[:, 1], np.array(state["held"][rid], dtype=object), colors)
            strips += more[0]
            cols += more[1]
        if strips:
            rec.log(TRAILS, rr.LineStrips2D(strips, colors=cols))


def _style_series(rec: rr.RecordingStream, robot_ids, task_ids, focus, charges) -> None:
    """The live plots' lines, named and coloured, once per team (static): energies and charges one line per robot,
    the focus robot's one per task, the others' held tasks one per robot."""
    colors = _color_table(task_ids)
    ids = list(robot_ids)
    by_robot = [_robot_color(k) for k in range(len(ids))]
    rec.log(LIVE_ENERGY, rr.SeriesLines(colors=by_robot, names=[f"{r} log10 energy" for r in ids]), static=True)
    others = [r for r in ids if r != focus]
    rec.log(LIVE_HELD, rr.SeriesLines(names=[f"{r} s of its task" for r in others]), static=True)
    if focus in ids:
        rec.log(
            live_focus_path(focus),
            rr.SeriesLines(colors=[colors[t] for t in task_ids], names=[f"{focus} s_{t}" for t in task_ids]),
            static=True,
        )
    if charges is not None:
        rec.log(LIVE_CHARGE, rr.SeriesLines(colors=by_robot, names=[f"{r} charge (J)" for r in ids]), static=True)


def _add_series(state: dict, step, t, robot_ids, task_ids, held, energies, s, focus, charges) -> None:
    """The step's plot values, kept until `flush_live` sends them: {path: [(step, t, values, colours or None)]}."""
    series = state["series"]
    colors = _color_table(task_ids)
    series.setdefault(LIVE_ENERGY, []).append((step, t, log_energy(energies), None))
    series.setdefault(ENERGY_SUM, []).append((step, t, log_energy([np.sum(energies**2)]), None))
    col = {tid: j for j, tid in enumerate(task_ids)}
    others = [i for i, rid in enumerate(robot_ids) if rid != focus]
    if others:
        values = np.array([s[i, col[held[i]]] if held[i] in col else np.nan for i in others])
        series.setdefault(LIVE_HELD, []).append((step, t, values, [colors.get(held[i], colors[""]) for i in others]))
    if focus in robot_ids:
        series.setdefault(live_focus_path(focus), []).append((step, t, s[list(robot_ids).index(focus)], None))
    if charges is not None:
        series.setdefault(LIVE_CHARGE, []).append((step, t, np.asarray(charges, dtype=float), None))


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
    The scene every LIVE_POSE_EVERY steps, the plots' values every LIVE_SERIES_STRIDE, the status texts at each change.
    """
    rec.set_time(TIMELINE_STEP, sequence=int(step))
    rec.set_time(TIMELINE_TIME, duration=float(t))
    task_ids = list(tasks.ids)
    colors = _color_table(task_ids)
    px, py, theta = (np.asarray(v, dtype=float) for v in (px, py, theta))
    held = ["" if h is None else str(h) for h in task_ids_held]
    state = _LIVE_TRAILS.setdefault(rec, {"n": 0, "paths": {}, "held": {}, "series": {}, "ids": None})
    if state.get("ids") != (ids := (tuple(robot_ids), tuple(task_ids), charges is not None)):
        flush_live(rec)  # the rows of the team before: a plot's lines are one per robot (or task)
        state["ids"] = ids
        rec.log(
            ROBOTS,
            rr.Points2D.from_fields(
                labels=list(robot_ids), radii=[_kind_radius(k) for k in kinds], show_labels=True, draw_order=10.0
            ),
            rr.Arrows2D.from_fields(radii=[0.008], draw_order=11.0),
            rr.LineStrips2D.from_fields(radii=[0.004], draw_order=6.0),
            static=True,
        )
        _style_series(rec, robot_ids, task_ids, focus, charges)
    n = state["n"]
    if n % LIVE_POSE_EVERY == 0:
        _log_scene(rec, tasks, t, kinds, px, py, theta, held, colors)
    _log_trails(rec, state, robot_ids, px, py, held, colors)
    if n % LIVE_SERIES_STRIDE == 0:
        energies = np.asarray(energies, dtype=float)
        s = np.asarray(s, dtype=float).reshape(len(robot_ids), len(task_ids))
        _add_series(state, step, t, robot_ids, task_ids, held, energies, s, focus, charges)
    state["n"] = n + 1
    if state["n"] % LIVE_SERIES_EVERY == 0:
        flush_live(rec)
    _log_status(rec, state, robot_ids, held, solver)


def _log_scene(rec: rr.RecordingStream, tasks, t, kinds, px, py, theta, held, colors) -> None:
    """The robots (coloured by task), their headings and assignment lines in one entity (ROBOTS) and one call, so one
    message per flush, not three; the moving goals where they are at t."""
    task_ids = list(tasks.ids)
    marks = _goal_table(tasks, [t])[0, 1:]
    goal_of = {tid: tuple(map(float, g)) for tid, g in zip(task_ids, marks) if np.all(np.isfinite(g))}
    moving = [m for m, task in enumerate(tasks) if task.moving and np.all(np.isfinite(marks[m]))]
    if moving:
        rec.log(MOVING_TASKS, rr.Points2D(marks[moving]))
    pos = np.column_stack([px, py])
    parts: list = [rr.Points2D.from_fields(positions=pos, colors=[colors.get(h, colors[""]) for h in held])]
    uni = [i for i, k in enumerate(kinds) if _kind_arrow(k)]
    if uni:
        vec = HEADING_LENGTH * np.column_stack([np.cos(theta[uni]), np.sin(theta[uni])])
        parts.append(rr.Arrows2D(origins=pos[uni], vectors=vec, colors=[colors.get(held[i], colors[""]) for i in uni]))
    lines = [(pos[i], goal_of[h]) for i, h in enumerate(held) if h in goal_of]
    parts.append(
        rr.LineStrips2D([list(map(tuple, (p, g))) for p, g in lines], colors=[colors[h] for h in held if h in goal_of])
    )
    rec.log(ROBOTS, *parts)


def _log_status(rec: rr.RecordingStream, state: dict, robot_ids, held: list, solver) -> None:
    """The solver's status and each robot's task change, at the step they change."""
    if solver is not None and solver != state.get("solver"):
        rec.log(STATUS_SOLVER, rr.TextLog(f"solver: {solver}", level="INFO" if solver == "optimal" else "WARN"))
        state["solver"] = solver
    prev = state.get("prev_held")
    if prev is not None:
        for rid, a, b in zip(robot_ids, prev, held):
            if a != b:
                rec.log(STATUS_ALLOCATION, rr.TextLog(f"{rid}: {a or 'none'} -> {b or 'none'}", level="INFO"))
    state["prev_held"] = held


def flush_live(rec: rr.RecordingStream) -> None:
    """Send the live plot values not sent yet, one send_columns per plot (log_step batches them)."""
    state = _LIVE_TRAILS.get(rec)
    if not state:
        return
    for path, rows in state["series"].items():
        if rows:
            steps, times, values, colors = zip(*rows)
            columns = list(rr.Scalars.columns(scalars=np.asarray(values, dtype=np.float64)))
            if colors[0] is not None:  # the others' lines take the colour of the task each holds
                packed = [[(r << 24) | (g << 16) | (b << 8) | a for r, g, b, a in row] for row in colors]  # 0xRRGGBBAA
                columns += list(rr.SeriesLines.columns(colors=np.asarray(packed, dtype=np.uint32)))
            rec.send_columns(
                path,
                indexes=[
                    rr.TimeColumn(TIMELINE_STEP, sequence=np.asarray(steps, dtype=np.int64)),
                    rr.TimeColumn(TIMELINE_TIME, duration=np.asarray(times, dtype=np.float64)),
                ],
                columns=columns,
            )
            rows.clear()
