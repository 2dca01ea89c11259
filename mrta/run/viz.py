"""Rerun (0.41) visualisation: the one home of the entity paths, the blueprint and the recording.

Every process (embedded run, robots, allocator, learner) logs into one recording with application id
"mrta"; pass the same `recording_id` to `open_recording` in each process and the viewer merges their
streams. Timelines "step" (sequence) and "sim_time" (s); coordinates in metres, x right, y up. The entity
paths are the module's constants below: `world/...` (arena, regions, tasks, robots, headings, assignment,
trails; what each process measured under `world/agents/<robot>` and `world/learner/...`), `energy/...`,
`specialization/<robot>/<task>`, `status/...` and `processes/...` (each process's own inputs and events,
logged through mrta.run.viz_processes and mrta.run.live).

The viewer's 2-D view draws y downwards (image convention); a static Transform3D scaling y by -1 on each
child of world/ (`FLIPPED`) shows the arena the right way up while every logged coordinate stays the
scenario's. The energy plots show log10 of the energies (`log_energy`). This module: the paths, the blueprint and the static scene. Where a recording goes (files,
viewers, the recorder): mrta.run.viz_sinks; live logging per control step: mrta.run.viz_live; a finished
run, column-wise: mrta.run.viz_trace.
"""

from __future__ import annotations

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from mrta.run.plot_style import GOAL_RADIUS, NO_TASK_COLOR, REGION_COLOR, held_intervals, hex_to_rgb, task_colors
from mrta.sim.kinds import ROBOT_KINDS
from mrta.sim.robotarium import ROBOT_RADIUS

APP_ID = "mrta"

WORLD = "world"
ARENA = "world/arena"
REGIONS = "world/regions"
TASKS = "world/tasks"
TASK_PATHS = "world/task_paths"
MOVING_TASKS = "world/moving_tasks"
ROBOTS = "world/robots"
HEADINGS = "world/headings"
ASSIGNMENT = "world/assignment"
TRAILS = "world/trails"
AXES = "world/axes"
# The children of world/ that carry the y-flip (see the module docstring).
AGENTS = "world/agents"
LEARNER_WORLD = "world/learner"
PROCESSES = "processes"

FLIPPED = (
    ARENA,
    AXES,
    REGIONS,
    TASKS,
    TASK_PATHS,
    MOVING_TASKS,
    ROBOTS,
    HEADINGS,
    ASSIGNMENT,
    TRAILS,
    AGENTS,
    LEARNER_WORLD,
)
ENERGY = "energy"
ENERGY_SUM = "energy/sum"
SPECIALIZATION = "specialization"
CHARGE = "charge"  # each robot's battery charge, J (docs/method.md sec. 13)
# The live view's plots: one entity per plot, one line per instance (a robot, or the focus robot's task), so a
# team's plots are a handful of messages, not one per robot and task. No robot id has a '.' (validate.ID_PATTERN).
LIVE_ENERGY = "energy/per.robot"
LIVE_CHARGE = "charge/per.robot"
LIVE_HELD = "specialization/held.task"  # each other robot's specialization for the task it holds
STATUS = "status"
STATUS_SOLVER = "status/solver"
STATUS_ALLOCATION = "status/allocation"
# The wall-clock time (unix s) at which the team's step was taken, once a second, in no view: `mrta bench view`
# compares it with the time the viewer shows.
CLOCK = "clock/wall"

TIMELINE_STEP = "step"
TIMELINE_TIME = "sim_time"

HEADING_LENGTH = 0.12
LEGEND_LINES = 3  # a specialization plot of at most this many lines shows its legend (below the curves)
ENERGY_FLOOR = 1e-12  # energies are plotted as log10(max(E, ENERGY_FLOOR)): an energy of 0 is -12
AXIS_TICK = 0.5  # m between the arena's axis ticks
LIVE_WINDOW = 30.0  # s of run time a live view's plots show (each frame draws a bounded number of points)
FLUSH_TIMEOUT = 5.0  # s a recording's last flush may take (a gRPC sink whose viewer is not there waits for ever)

ROBOT_PALETTE = ["#e41a1c", "#377eb8", "#4daf4a", "#984ea3", "#ff7f00", "#a65628", "#f781bf", "#999999"]
# the energy sum's line: a blue that reads on the viewer's light and dark themes alike (a near-white one vanished)
SUM_COLOR = (0, 114, 178)


def trail_path(robot: str) -> str:
    return f"{TRAILS}/{robot}"


def energy_path(robot: str) -> str:
    return f"{ENERGY}/{robot}"


def charge_path(robot: str) -> str:
    return f"{CHARGE}/{robot}"


def live_focus_path(robot: str) -> str:
    """The live view's specializations of the focus robot: one line per task."""
    return f"{SPECIALIZATION}/{robot}/per.task"


def specialization_path(robot: str, task: str) -> str:
    return f"{SPECIALIZATION}/{robot}/{task}"


def _rgb(color: str, alpha: int = 255) -> tuple:
    return (*hex_to_rgb(color), alpha)


def _color_table(task_ids) -> dict:
    """{task id: (r, g, b, a)} plus '' -> grey (no task)."""
    table = {t: _rgb(c) for t, c in task_colors(list(task_ids)).items()}
    table[""] = _rgb(NO_TASK_COLOR)
    return table


def _robot_color(k: int) -> tuple:
    return _rgb(ROBOT_PALETTE[k % len(ROBOT_PALETTE)])


def _kind_radius(kind: str) -> float:
    cls = ROBOT_KINDS.get(kind)
    return cls.style.radius if cls is not None else ROBOT_RADIUS


def _kind_arrow(kind: str) -> bool:
    cls = ROBOT_KINDS.get(kind)
    return bool(cls is not None and cls.style.heading_arrow)


def _goal_table(tasks, times) -> np.ndarray:
    """(T, 1 + M, 2): row 1 + m is where task m's goal is drawn at each time (NaN: nowhere); row 0 = no task."""
    times = np.atleast_1d(np.asarray(times, dtype=float))
    table = np.full((len(times), 1 + len(tasks), 2), np.nan)
    table[:, 1:] = tasks.marker_points(0.0)
    if tasks.moving:
        for k, t in enumerate(times):
            table[k, 1:] = tasks.marker_points(float(t))
    return table


# ---- blueprint ------------------------------------------------------------------------------


def _series(
    origin: str, name: str, contents=None, axis=None, legend: bool = False, window: float | None = None
) -> rrb.TimeSeriesView:
    """A plot; `window`: it shows (and its frames query) only the last `window` s of run time before the cursor."""
    corner = rrb.Corner2D.LeftBottom  # below the curves: the axis leaves a band there (`_s_axis`)
    ranges = None
    if window is not None:
        cursor = rrb.TimeRangeBoundary.cursor_relative
        ranges = rrb.VisibleTimeRange(TIMELINE_TIME, start=cursor(seconds=-window), end=cursor(seconds=0.0))
    return rrb.TimeSeriesView(
        origin=origin,
        contents=contents or ["+ $origin/**"],
        name=name,
        axis_y=axis,
        plot_legend=rrb.PlotLegend(corner=corner, visible=legend),
        time_ranges=ranges,
    )


def s_range(lines: int) -> tuple[float, float]:
    """The specialization axis (values in [0, 1]): with a legend of `lines` rows (~18 px each in a ~170 px
    plot) it starts below 0, so the legend sits in the band under the curves, never over them."""
    band = min(0.6, (18 * lines + 10) / 170) if lines else 0.0
    return (-1.05 * band / (1 - band) if band else -0.02, 1.05)


def _s_axis(lines: int) -> rrb.ScalarAxis:
    return rrb.ScalarAxis(range=s_range(lines), zoom_lock=False)


def blueprint(scenario=None, window: float | None = None) -> rrb.Blueprint:
    """Arena on the left (big, with axes in m); on the right three plots of one height each (~170 px at
    1280x720; a live view's show the last `window` s, LIVE_WINDOW, a finished run's all of it): the energies (log10: Rerun has no log axis; the sum and per robot in tabs), the focus robot's
    specializations, the others' (and the solver / allocation log) in tabs. A plot keeps its legend only where it
    fits under the curves (at most LEGEND_LINES lines); the others' lines take their tasks' colours, as in the
    arena, and name themselves on hover."""
    robots = list(scenario.robot_ids) if scenario is not None else []
    tasks = len(scenario.task_ids) if scenario is not None else 0
    focus = (scenario.focus_robot or (robots[0] if robots else "")) if scenario is not None else ""
    spatial = rrb.Spatial2DView(
        origin=WORLD, name="arena (m)", visual_bounds=rrb.VisualBounds2D(x_range=[-1.8, 1.7], y_range=[-1.2, 1.1])
    )
    batteries = scenario is not None and any(getattr(r, "battery", None) for r in scenario.robots)
    energy = rrb.Tabs(
        _series(ENERGY_SUM, "log10 sum of squared task energies", legend=False, window=window),
        _series(ENERGY, "log10 task energy per robot", ["+ $origin/**", f"- /{ENERGY_SUM}"], window=window),
        *(
            [_series(CHARGE, "battery charge (J)", legend=len(robots) <= LEGEND_LINES, window=window)]
            if batteries
            else []
        ),
    )
    legend = 0 < tasks <= LEGEND_LINES
    rows: list = [energy]
    if focus:
        rows.append(
            _series(
                f"{SPECIALIZATION}/{focus}",
                f"specialization of {focus}",
                axis=_s_axis(tasks * legend),
                legend=legend,
                window=window,
            )
        )
        others = _series(
            SPECIALIZATION,
            "specializations of the others",
            ["+ $origin/**", f"- /{SPECIALIZATION}/{focus}/**"],
            axis=_s_axis(0),
            window=window,
        )
    else:
        others = _series(SPECIALIZATION, "specializations", axis=_s_axis(0), window=window)
    rows.append(rrb.Tabs(others, rrb.TextLogView(origin=STATUS, name="solver / allocation")))
    return rrb.Blueprint(
        rrb.Horizontal(spatial, rrb.Vertical(*rows, row_shares=[1] * len(rows)), column_shares=[3, 2]),
        rrb.BlueprintPanel(state="collapsed"),
        rrb.SelectionPanel(state="collapsed"),
        rrb.TimePanel(timeline=TIMELINE_TIME, state="collapsed"),
    )


# ---- static content -------------------------------------------------------------------------


def log_static(rec: rr.RecordingStream, scenario) -> None:
    """Arena, regions, static goals, moving goals' paths, and the styling of every time series, all static."""
    from mrta.sim.world import Arena

    a = getattr(scenario, "arena", None) or Arena()
    colors = _color_table(scenario.task_ids)
    for ent in FLIPPED:
        rec.log(ent, rr.Transform3D(scale=[1.0, -1.0, 1.0]), static=True)
    rec.log(
        ARENA,
        rr.LineStrips2D(
            [[(a.x_min, a.y_min), (a.x_max, a.y_min), (a.x_max, a.y_max), (a.x_min, a.y_max), (a.x_min, a.y_min)]],
            colors=[(200, 200, 200)],
            radii=[0.008],
            draw_order=1.0,
        ),
        static=True,
    )
    if scenario.regions:
        rec.log(
            REGIONS,
            rr.Boxes2D(
                mins=[(g.x_min, g.y_min) for g in scenario.regions],
                sizes=[(g.x_max - g.x_min, g.y_max - g.y_min) for g in scenario.regions],
                colors=[_rgb(REGION_COLOR, 255)] * len(scenario.regions),
                radii=[0.01],
                labels=[f"{g.id} a={g.a:g} m/s" for g in scenario.regions],
                show_labels=True,
                draw_order=0.0,
            ),
            static=True,
        )
    _log_axes(rec, a)
    _log_tasks(rec, scenario, colors)
    rec.log(
        ROBOTS, rr.Points2D.from_fields(labels=list(scenario.robot_ids), show_labels=True, draw_order=10.0), static=True
    )
    rec.log(HEADINGS, rr.Arrows2D.from_fields(radii=[0.008], draw_order=11.0), static=True)
    rec.log(ASSIGNMENT, rr.LineStrips2D.from_fields(radii=[0.004], draw_order=6.0), static=True)
    rec.log(TRAILS, rr.LineStrips2D.from_fields(radii=[0.006], draw_order=5.0), static=True)  # the live view's
    for k, rid in enumerate(scenario.robot_ids):
        rec.log(trail_path(rid), rr.LineStrips2D.from_fields(radii=[0.006], draw_order=5.0), static=True)
        rec.log(energy_path(rid), rr.SeriesLines(colors=[_robot_color(k)], names=[f"{rid} log10 energy"]), static=True)
        for tid in scenario.task_ids:
            rec.log(
                specialization_path(rid, tid),
                rr.SeriesLines(colors=[colors[tid]], names=[f"{rid} s_{tid}"]),
                static=True,
            )
    rec.log(ENERGY_SUM, rr.SeriesLines(colors=[SUM_COLOR], names=["log10 sum of energy^2"], widths=[2.0]), static=True)


def log_energy(values) -> np.ndarray:
    """What the energy plots show: log10 of the energies, an energy of 0 (or below ENERGY_FLOOR) at the floor."""
    return np.log10(np.maximum(np.asarray(values, dtype=float), ENERGY_FLOOR))


def _log_axes(rec: rr.RecordingStream, a) -> None:
    """Ticks every AXIS_TICK m under and left of the arena, labelled in m (the 2-D view draws no axes)."""
    xs = np.arange(np.ceil(a.x_min / AXIS_TICK), np.floor(a.x_max / AXIS_TICK) + 1) * AXIS_TICK
    ys = np.arange(np.ceil(a.y_min / AXIS_TICK), np.floor(a.y_max / AXIS_TICK) + 1) * AXIS_TICK
    ticks = [[(x, a.y_min), (x, a.y_min - 0.04)] for x in xs] + [[(a.x_min, y), (a.x_min - 0.04, y)] for y in ys]
    rec.log(f"{AXES}/ticks", rr.LineStrips2D(ticks, colors=[(160, 160, 160)], radii=[0.004]), static=True)
    at = [(x, a.y_min - 0.1) for x in xs] + [(a.x_min - 0.14, y) for y in ys] + [(a.x_min - 0.14, a.y_min - 0.1)]
    text = [f"{x:g}" for x in xs] + [f"{y:g}" for y in ys] + ["m"]
    rec.log(
        f"{AXES}/labels",
        rr.Points2D(at, radii=[0.001], colors=[(160, 160, 160)], labels=text, show_labels=True),
        static=True,
    )


def _log_tasks(rec: rr.RecordingStream, scenario, colors: dict) -> None:
    """The static goals, the moving goals' paths, and the moving goals' styling (their points come per step)."""
    fixed = [(t.id, t.task.marker(0.0)) for t in scenario.tasks if not t.task.moving]
    fixed = [(tid, g) for tid, g in fixed if g is not None]
    if fixed:
        rec.log(
            TASKS,
            rr.Points2D(
                [g for _, g in fixed],
                radii=[GOAL_RADIUS],
                colors=[colors[tid][:3] + (150,) for tid, _ in fixed],
                labels=[tid for tid, _ in fixed],
                show_labels=True,
                draw_order=8.0,
            ),
            static=True,
        )
    paths = [(t.id, t.task.path()) for t in scenario.tasks]
    paths = [(tid, path) for tid, path in paths if path is not None]
    if paths:
        rec.log(
            TASK_PATHS,
            rr.LineStrips2D(
                [path for _, path in paths],
                radii=[0.005],
                colors=[colors[tid][:3] + (180,) for tid, _ in paths],
                draw_order=2.0,
            ),
            static=True,
        )
    moving = [t.id for t in scenario.tasks if t.task.moving]
    if moving:
        rec.log(
            MOVING_TASKS,
            rr.Points2D.from_fields(
                radii=[GOAL_RADIUS],
                colors=[colors[tid][:3] + (150,) for tid in moving],
                labels=moving,
                show_labels=True,
                draw_order=8.0,
            ),
            static=True,
        )


def trail_strips(px, py, held, colors) -> tuple:
    """Split a (decimated) path into one strip per held-task interval, each joined to the next.

    held: per point a key of `colors` (a dict or an array indexed by task code)."""
    strips, cols = [], []
    pts = np.column_stack([px, py])
    held = np.asarray(held)
    for a, b, key in held_intervals(held):
        stop = min(b + 1, len(pts))
        if stop - a >= 2:
            strips.append(pts[a:stop])
            cols.append(colors[key])
    return strips, cols
