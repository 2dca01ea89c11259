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
scenario's. Live logging: `log_step` per control step. Finished embedded runs: `write_trace_recording`,
column-wise with `send_columns` (fast).
"""

from __future__ import annotations

import atexit
import math
import os
import shutil
import socket
import subprocess
import sys
import time
import weakref
from collections import deque
from pathlib import Path
from urllib.parse import quote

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
# The children of world/ that carry the y-flip (see the module docstring).
AGENTS = "world/agents"
LEARNER_WORLD = "world/learner"
PROCESSES = "processes"

FLIPPED = (ARENA, REGIONS, TASKS, TASK_PATHS, MOVING_TASKS, ROBOTS, HEADINGS, ASSIGNMENT, TRAILS, AGENTS, LEARNER_WORLD)
ENERGY = "energy"
ENERGY_SUM = "energy/sum"
SPECIALIZATION = "specialization"
STATUS = "status"
STATUS_SOLVER = "status/solver"
STATUS_ALLOCATION = "status/allocation"

TIMELINE_STEP = "step"
TIMELINE_TIME = "sim_time"

HEADING_LENGTH = 0.12
TRAIL_ROWS = 200  # a finished run's trails are re-logged this many times (growing)
TRAIL_POINTS = 600  # at most this many points per trail row (decimated)
# The live view's volume stays flat over a run, so a browser's viewer keeps up with a 16-robot team:
LIVE_TRAIL_EVERY = 15  # steps between live trail updates (0.5 s at 30 Hz)
LIVE_TRAIL_STRIDE = 6  # live trails keep every 6th point ...
LIVE_TRAIL_POINTS = 150  # ... the last 150 of them (30 s at 30 Hz): each update is bounded, never the whole path
FLUSH_TIMEOUT = 5.0  # s a recording's last flush may take (a gRPC sink whose viewer is not there waits for ever)
LIVE_SERIES_EVERY = 15  # steps of energies and specializations sent together, one message per plot line

ROBOT_PALETTE = ["#e41a1c", "#377eb8", "#4daf4a", "#984ea3", "#ff7f00", "#a65628", "#f781bf", "#999999"]
SUM_COLOR = (240, 240, 240)


def trail_path(robot: str) -> str:
    return f"{TRAILS}/{robot}"


def energy_path(robot: str) -> str:
    return f"{ENERGY}/{robot}"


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


def blueprint(scenario=None) -> rrb.Blueprint:
    """Arena on the left (big); energy sum, per-robot energies, specializations (focus robot first) right."""
    robots = list(scenario.robot_ids) if scenario is not None else []
    focus = (scenario.focus_robot or (robots[0] if robots else "")) if scenario is not None else ""
    spatial = rrb.Spatial2DView(
        origin=WORLD, name="arena", visual_bounds=rrb.VisualBounds2D(x_range=[-1.7, 1.7], y_range=[-1.1, 1.1])
    )
    series = [
        rrb.TimeSeriesView(origin=ENERGY_SUM, name="sum of squared task energies"),
        rrb.TimeSeriesView(origin=ENERGY, contents=["+ $origin/**", f"- /{ENERGY_SUM}"], name="task energy per robot"),
    ]
    s_axis = rrb.ScalarAxis(range=(0.0, 1.05), zoom_lock=False)
    if focus:
        series.append(
            rrb.TimeSeriesView(origin=f"{SPECIALIZATION}/{focus}", name=f"specialization of {focus}", axis_y=s_axis)
        )
        others = rrb.TimeSeriesView(
            origin=SPECIALIZATION,
            contents=["+ $origin/**", f"- /{SPECIALIZATION}/{focus}/**"],
            name="specializations of the others",
            axis_y=s_axis,
        )
    else:
        others = rrb.TimeSeriesView(origin=SPECIALIZATION, name="specializations", axis_y=s_axis)
    series.append(rrb.Tabs(others, rrb.TextLogView(origin=STATUS, name="solver / allocation")))
    return rrb.Blueprint(
        rrb.Horizontal(spatial, rrb.Vertical(*series), column_shares=[3, 2]),
        rrb.BlueprintPanel(state="collapsed"),
        rrb.SelectionPanel(state="collapsed"),
        rrb.TimePanel(timeline=TIMELINE_TIME, state="expanded"),
    )


# ---- the recording --------------------------------------------------------------------------


def _grpc_url(url: str) -> str:
    """'host:port' or a full rerun+http URL -> the proxy URL GrpcSink wants."""
    if "://" in url:
        return url
    return f"rerun+http://{url}/proxy"


def viewer_reachable(url: str, timeout: float = 1.0) -> bool:
    """Whether something listens at a viewer URL's host and port ('host:port' or rerun+http://host:port/...)."""
    from urllib.parse import urlsplit

    try:
        parts = urlsplit(_grpc_url(url))
        host, port = parts.hostname, parts.port
    except ValueError:
        return False
    if not host or not port:
        return False
    try:
        with socket.create_connection((host, port), timeout=timeout):
            return True
    except OSError:
        return False


_SERVERS: list = []  # web-viewer server processes started here (ended at exit)
_SERVED: weakref.WeakSet = weakref.WeakSet()  # recordings streaming to them (flushed first)


def _rerun_cli() -> str | None:
    """The viewer binary itself (not the `rerun` wrapper script, whose child would outlive a terminate)."""
    try:
        import rerun_cli

        exe = Path(rerun_cli.__file__).parent / ("rerun.exe" if sys.platform.startswith("win") else "rerun")
        if exe.exists():
            return str(exe)
    except ImportError:
        pass
    return shutil.which("rerun")


def _port_free(port: int) -> bool:
    """Whether a listener could bind 127.0.0.1:port now (nothing listens there)."""
    with socket.socket() as sock:
        try:
            sock.bind(("127.0.0.1", port))
        except OSError:
            return False
    return True


def _wait_port(port: int, timeout: float) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        with socket.socket() as sock:
            sock.settimeout(0.2)
            if sock.connect_ex(("127.0.0.1", port)) == 0:
                return True
        time.sleep(0.05)
    return False


def stop_web_viewers() -> None:
    """End the web-viewer processes `start_web_viewer` started (also run at exit)."""
    for rec in list(_SERVED):
        try:
            rec.flush(timeout_sec=5.0)
            rec.disconnect()
        except Exception:
            pass
    while _SERVERS:
        proc = _SERVERS.pop()
        if proc.poll() is None:
            proc.terminate()
            try:
                proc.wait(timeout=5)
            except subprocess.TimeoutExpired:
                proc.kill()


atexit.register(stop_web_viewers)


def start_web_viewer(grpc_port: int = 9876, web_port: int = 9090, timeout: float = 20.0) -> str:
    """Start a gRPC server and the web viewer on loopback (a `rerun --serve-web --bind 127.0.0.1`
    process, ended when this process exits); returns the gRPC proxy URL to log to.

    (`rr.serve_web_viewer` in 0.41 always binds all interfaces; the CLI's --bind does not.)
    """
    cli = _rerun_cli()
    if cli is None:
        raise RuntimeError("the rerun executable is not installed (pip install rerun-sdk)")
    busy = [str(p) for p in (grpc_port, web_port) if not _port_free(p)]
    if busy:  # else the new server fails to bind and the port answers for another launch's viewer
        from mrta.errors import UserError

        raise UserError(
            f"127.0.0.1:{' and :'.join(busy)} already in use (another launch's viewer?): give this one "
            "--grpc-port and --web-port of its own, or stream to that viewer with --rerun-url"
        )
    env = dict(os.environ, RERUN_APP_ONLY="true")
    proc = subprocess.Popen(
        [cli, "--serve-web", "--bind", "127.0.0.1", "--port", str(grpc_port), "--web-viewer-port", str(web_port)],
        stdin=subprocess.DEVNULL,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        env=env,
    )
    _SERVERS.append(proc)
    if not _wait_port(grpc_port, timeout) or proc.poll() is not None:
        stop_web_viewers()
        raise RuntimeError(f"the rerun web viewer did not start on 127.0.0.1:{grpc_port} / :{web_port}")
    url = _grpc_url(f"127.0.0.1:{grpc_port}")
    print(f"rerun web viewer: http://127.0.0.1:{web_port}/?url={quote(url, safe='')}", file=sys.stderr)
    return url


def start_recorder(path, port: int, timeout: float = 20.0) -> tuple[subprocess.Popen, str]:
    """A `rerun --save PATH` process on loopback: every process of a launch streams to it, and it writes
    their merged recording to PATH. Returns (process, gRPC URL); end it with `stop_recorder`."""
    cli = _rerun_cli()
    if cli is None:
        raise RuntimeError("the rerun executable is not installed (pip install rerun-sdk)")
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    proc = subprocess.Popen(
        [cli, "--save", str(path), "--bind", "127.0.0.1", "--port", str(port)],
        stdin=subprocess.DEVNULL,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        env=dict(os.environ, RERUN_APP_ONLY="true"),
    )
    if not _wait_port(port, timeout) or proc.poll() is not None:
        proc.kill()
        raise RuntimeError(f"the rerun recorder did not start on 127.0.0.1:{port}")
    return proc, _grpc_url(f"127.0.0.1:{port}")


def stop_recorder(proc: subprocess.Popen, timeout: float = 5.0) -> None:
    """SIGINT, so the recorder writes out what it received, then wait (kill after `timeout`)."""
    import signal

    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def open_recording(
    recording_id=None,
    save_path=None,
    serve_web=False,
    web_port=None,
    spawn=False,
    connect_url=None,
    scenario=None,
    grpc_port=None,
) -> rr.RecordingStream:
    """A RecordingStream (not the global one) with application id "mrta", its sinks and the blueprint.

    save_path: write an .rrd; serve_web: a gRPC server and the web viewer, both on loopback
    (gRPC on grpc_port, default 9876, or 9877 when spawning too; web on web_port, default 9090;
    the URL to open is printed to stderr); spawn: start the native viewer and stream to it;
    connect_url: stream to a running viewer or server ("host:port" or
    "rerun+http://host:port/proxy"), or to each of a list of them. All sinks are attached before anything is logged (data
    logged earlier would not reach a file sink). Without any sink the data stays buffered in memory.
    """
    rec = rr.RecordingStream(APP_ID, recording_id=recording_id)
    bp = blueprint(scenario)
    sinks = []
    if save_path is not None:
        Path(save_path).parent.mkdir(parents=True, exist_ok=True)
        sinks.append(rr.FileSink(str(save_path)))
    if spawn:
        rr.spawn(port=9876, connect=False)
        sinks.append(rr.GrpcSink(_grpc_url("127.0.0.1:9876")))
    if serve_web:
        sinks.append(rr.GrpcSink(start_web_viewer(grpc_port or (9877 if spawn else 9876), web_port or 9090)))
    for url in [connect_url] if isinstance(connect_url, str) else list(connect_url or ()):
        sinks.append(rr.GrpcSink(_grpc_url(url)))
    if sinks:
        rec.set_sinks(*sinks)
    if serve_web:
        _SERVED.add(rec)
    rec.send_blueprint(bp)
    return rec


def send_blueprint_first(url: str, scenario, recording_id: str | None) -> None:
    """The designed layout to a viewer the moment it is up, before any process logs: a viewer opened early
    would otherwise lay the first entities it sees out in its own automatic grid."""
    rec = rr.RecordingStream(APP_ID, recording_id=recording_id)
    rec.set_sinks(rr.GrpcSink(_grpc_url(url)))
    rec.send_blueprint(blueprint(scenario))
    rec.flush(timeout_sec=FLUSH_TIMEOUT)
    rec.disconnect()


def close_recording(rec: rr.RecordingStream) -> None:
    """Flush (FLUSH_TIMEOUT at most: a viewer that is gone never holds a run's end) and detach every sink
    (finishes an .rrd file's footer)."""
    flush_live(rec)
    rec.flush(timeout_sec=FLUSH_TIMEOUT)
    rec.disconnect()


# ---- static content -------------------------------------------------------------------------


def log_static(rec: rr.RecordingStream, scenario) -> None:
    """Arena, regions, static goals, moving goals' paths, and the styling of every time series, all static."""
    from mrta.sim.world import Arena

    a = Arena()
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
    _log_tasks(rec, scenario, colors)
    rec.log(
        ROBOTS, rr.Points2D.from_fields(labels=list(scenario.robot_ids), show_labels=True, draw_order=10.0), static=True
    )
    rec.log(HEADINGS, rr.Arrows2D.from_fields(radii=[0.008], draw_order=11.0), static=True)
    rec.log(ASSIGNMENT, rr.LineStrips2D.from_fields(radii=[0.004], draw_order=6.0), static=True)
    for k, rid in enumerate(scenario.robot_ids):
        rec.log(trail_path(rid), rr.LineStrips2D.from_fields(radii=[0.006], draw_order=5.0), static=True)
        rec.log(energy_path(rid), rr.SeriesLines(colors=[_robot_color(k)], names=[f"{rid} energy"]), static=True)
        for tid in scenario.task_ids:
            rec.log(
                specialization_path(rid, tid),
                rr.SeriesLines(colors=[colors[tid]], names=[f"{rid} s_{tid}"]),
                static=True,
            )
    rec.log(ENERGY_SUM, rr.SeriesLines(colors=[SUM_COLOR], names=["sum of energy^2"], widths=[2.0]), static=True)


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


# ---- live, per step --------------------------------------------------------------------------

_LIVE_TRAILS: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def _trail_strips(px, py, held, colors) -> tuple:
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
            strips, cols = _trail_strips(path[:, 0], path[:, 1], np.array(state["held"][rid], dtype=object), colors)
            if strips:
                rec.log(trail_path(rid), rr.LineStrips2D(strips, colors=cols))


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
) -> None:
    """One control step at time t: robots, headings, moving goals, assignment lines, trails, energies, specializations.

    tasks: the scenario's TaskSet (mrta.allocator.tasks), whose goals are drawn where they are at t. The
    specializations: every task's for the focus robot, the held task's for the others (a 16 x 8 team's 128
    lines would cost the viewer more than they show).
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
    series = state["series"]
    for i, rid in enumerate(robot_ids):
        series.setdefault(energy_path(rid), []).append((step, t, float(energies[i])))
        for j, tid in enumerate(task_ids):
            if rid == focus or tid == held[i]:
                series.setdefault(specialization_path(rid, tid), []).append((step, t, float(s[i, j])))
    series.setdefault(ENERGY_SUM, []).append((step, t, float(np.sum(energies**2))))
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


# ---- a finished run, column-wise -------------------------------------------------------------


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


def send_trace(rec: rr.RecordingStream, scenario, data: dict) -> None:
    """All temporal content of a finished run (the dict of `load_trace`), with send_columns."""
    robot_ids = [r for r in scenario.robot_ids if np.any(data["robot"] == r)]
    task_ids = list(scenario.task_ids)
    colors = _color_table(task_ids)
    tasks = scenario.task_set()
    steps, t, cols = _per_robot(data, robot_ids)
    T, N = cols["px"].shape
    if T == 0:
        return
    times = _time_columns(steps, t)
    px, py, theta, held = cols["px"], cols["py"], cols["theta"], cols["task"]
    kinds = (
        cols["kind"][0]
        if "kind" in cols
        else np.array([next(r.kind for r in scenario.robots if r.id == rid) for rid in robot_ids], dtype=object)
    )

    # held task as an integer code: 0 = none, 1 + m = task_ids[m]
    code_of = {tid: 1 + m for m, tid in enumerate(task_ids)}
    codes = np.vectorize(lambda h: code_of.get(h, 0), otypes=[np.int64])(held)
    palette = np.array([colors[""]] + [colors[tid] for tid in task_ids], dtype=np.uint32)
    palette_u32 = palette[:, 0] << 24 | palette[:, 1] << 16 | palette[:, 2] << 8 | palette[:, 3]
    rgba_u32 = palette_u32[codes]  # (T, N)

    # robots: one point per robot per step, coloured by the held task
    pos = np.stack([px, py], axis=-1)  # (T, N, 2)
    radii = np.tile(np.array([_kind_radius(k) for k in kinds], dtype=np.float32), T)
    rec.send_columns(
        ROBOTS,
        indexes=times,
        columns=rr.Points2D.columns(positions=pos.reshape(-1, 2), colors=rgba_u32.reshape(-1), radii=radii).partition(
            np.full(T, N)
        ),
    )
    uni = np.flatnonzero([_kind_arrow(k) for k in kinds])
    if len(uni):
        vec = HEADING_LENGTH * np.stack([np.cos(theta[:, uni]), np.sin(theta[:, uni])], axis=-1)
        rec.send_columns(
            HEADINGS,
            indexes=times,
            columns=rr.Arrows2D.columns(
                origins=pos[:, uni].reshape(-1, 2), vectors=vec.reshape(-1, 2), colors=rgba_u32[:, uni].reshape(-1)
            ).partition(np.full(T, len(uni))),
        )
    # moving goals: where each is at every step
    goal_table = _goal_table(tasks, t)  # (T, 1 + M, 2)
    moving = [1 + m for m, task in enumerate(tasks) if task.moving]
    if moving:
        rec.send_columns(
            MOVING_TASKS,
            indexes=times,
            columns=rr.Points2D.columns(positions=goal_table[:, moving].reshape(-1, 2)).partition(
                np.full(T, len(moving))
            ),
        )
    # assignment lines robot -> goal of its task, where it is at that step
    goal_at = np.take_along_axis(goal_table, codes[:, :, None], axis=1)  # (T, N, 2)
    has = (codes > 0) & np.all(np.isfinite(goal_at), axis=-1)
    segs = np.stack([pos, goal_at], axis=2)[has]  # (K, 2, 2), step-major
    rec.send_columns(
        ASSIGNMENT,
        indexes=times,
        columns=rr.LineStrips2D.columns(strips=_strips_array(segs), colors=rgba_u32[has]).partition(has.sum(axis=1)),
    )
    # trails: growing, decimated, one strip per held-task interval
    stride = max(1, math.ceil(T / TRAIL_POINTS))
    dec = np.arange(0, T, stride)
    rows = np.unique(np.concatenate([np.arange(0, T, max(1, math.ceil(T / TRAIL_ROWS))), [T - 1]]))
    for k, rid in enumerate(robot_ids):
        strips, scolors, lengths, keep = [], [], [], []
        for r in rows:
            idx = dec[: np.searchsorted(dec, r, side="right")]
            if idx[-1] != r:
                idx = np.append(idx, r)
            st, sc = _trail_strips(px[idx, k], py[idx, k], codes[idx, k], palette_u32)
            if not st:
                continue
            keep.append(r)
            strips += st
            scolors += sc
            lengths.append(len(st))
        if keep:
            rec.send_columns(
                trail_path(rid),
                indexes=_time_columns(steps, t, np.asarray(keep)),
                columns=rr.LineStrips2D.columns(
                    strips=_strips_array(strips), colors=np.asarray(scolors, dtype=np.uint32)
                ).partition(lengths),
            )
    # time series
    energy = cols["energy"]
    for k, rid in enumerate(robot_ids):
        rec.send_columns(energy_path(rid), indexes=times, columns=rr.Scalars.columns(scalars=energy[:, k]))
        for tid in task_ids:
            key = f"s_{tid}"
            if key in cols:
                rec.send_columns(
                    specialization_path(rid, tid), indexes=times, columns=rr.Scalars.columns(scalars=cols[key][:, k])
                )
    rec.send_columns(ENERGY_SUM, indexes=times, columns=rr.Scalars.columns(scalars=np.nansum(energy**2, axis=1)))
    # solver status when it changes; reallocations
    if "solver" in cols:
        status = cols["solver"][:, 0]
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
        for k, rid in enumerate(robot_ids):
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
