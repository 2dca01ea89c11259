"""What the robot processes and the learner log into the team's live recording (entity paths: mrta.run.viz).

Pure logging functions of plain data: a process calls them through mrta.run.live.ProcessLog (on its
logging thread). Times: the message's step (lock-step; -1 in real time) and t, on the viewer's
"step" and "sim_time" timelines, as the allocator logs its own steps.
"""

from __future__ import annotations

import numpy as np
import rerun as rr

from mrta.run.viz import AGENTS, HEADING_LENGTH, LEARNER_WORLD, PROCESSES, TIMELINE_STEP, TIMELINE_TIME
from mrta.sim.kinds import ROBOT_KINDS

PSI_SCALE = 3.0  # m drawn per m/s of disturbance (0.1 m/s, d_max, is 0.3 m)
FIELD_SCALE = 3.0
AGENT_COLOR = (255, 255, 255, 160)
PSI_COLOR = (255, 140, 0, 200)
FIELD_COLOR = (255, 140, 0, 120)


def agent_path(robot: str) -> str:
    return f"{AGENTS}/{robot}"


def agent_input_path(robot: str) -> str:
    return f"{PROCESSES}/agent/{robot}/input"


def agent_events_path(robot: str) -> str:
    return f"{PROCESSES}/agent/{robot}/events"


PSI = f"{LEARNER_WORLD}/psi"  # every robot's Psi box, one entity


def field_path(robot: str) -> str:
    return f"{LEARNER_WORLD}/field/{robot}"


LEARNER_EVENTS = f"{PROCESSES}/learner/events"


def _at(rec: rr.RecordingStream, step: int, t: float) -> None:
    if step >= 0:
        rec.set_time(TIMELINE_STEP, sequence=int(step))
    rec.set_time(TIMELINE_TIME, duration=float(t))


def log_agent_style(rec: rr.RecordingStream, robot: str, kind: str) -> None:
    """The names of the robot's input lines (static, once): its inputs are one entity, a line per input."""
    cls = ROBOT_KINDS.get(kind)
    names = cls.input_names if cls is not None else ("u1", "u2")
    rec.log(agent_input_path(robot), rr.SeriesLines(names=[f"{robot} {n}" for n in names]), static=True)


def log_agent_state(rec: rr.RecordingStream, robot: str, step: int, t: float, kind: str, x, u) -> None:
    """The pose the robot process measured (a point and, for a kind with a heading, an arrow: one entity) and the
    input it applied (one entity): two messages, whatever the kind."""
    _at(rec, step, t)
    x = np.asarray(x, dtype=float)
    parts: list = [rr.Points2D([x[:2]], radii=[0.02], colors=[AGENT_COLOR])]
    cls = ROBOT_KINDS.get(kind)
    if cls is not None and cls.style.heading_arrow:
        th = x[cls.heading_index]
        vector = HEADING_LENGTH * np.array([np.cos(th), np.sin(th)])
        parts.append(rr.Arrows2D(origins=[x[:2]], vectors=[vector], colors=[AGENT_COLOR]))
    rec.log(f"{agent_path(robot)}/pose", *parts)
    rec.log(agent_input_path(robot), rr.Scalars(np.asarray(u, dtype=float)))


def log_agent_event(rec: rr.RecordingStream, robot: str, step: int, t: float, text: str, level: str = "WARN") -> None:
    _at(rec, step, t)
    rec.log(agent_events_path(robot), rr.TextLog(f"{robot}: {text}", level=level))


def log_psi(rec: rr.RecordingStream, step: int, t: float, robots, xs, vertices) -> None:
    """The learner's Psi boxes (their x, y extent), each drawn at its robot's position, every robot's in one
    message (boxes and their names: one entity)."""
    _at(rec, step, t)
    centres, halves = [], []
    for x, v in zip(xs, vertices):
        v = np.asarray(v, dtype=float)[:, :2]
        lo, hi = v.min(axis=0), v.max(axis=0)
        centres.append(np.asarray(x, dtype=float)[:2] + PSI_SCALE * (lo + hi) / 2)
        halves.append(np.maximum(PSI_SCALE * (hi - lo) / 2, 1e-3))
    top = [c + np.array([0.0, h[1]]) for c, h in zip(centres, halves)]
    # the names as points' labels: a box's label is placed in the box's own frame, which the arena's y-flip
    # mirrors (it showed "Psi r4" next to r1); a point's label sits at the point, as the robots' names do
    rec.log(
        PSI,
        rr.Boxes2D(centers=centres, half_sizes=halves, colors=[PSI_COLOR]),
        rr.Points2D(top, radii=[0.001], colors=[PSI_COLOR], labels=[f"Psi {r}" for r in robots]),
    )


def log_field(rec: rr.RecordingStream, robot: str, t: float, points, mean) -> None:
    """The GP's mean disturbance (x, y components) at grid points of the arena."""
    rec.set_time(TIMELINE_TIME, duration=float(t))
    rec.log(
        field_path(robot),
        rr.Arrows2D(
            origins=np.asarray(points, dtype=float),
            vectors=FIELD_SCALE * np.asarray(mean, dtype=float)[:, :2],
            colors=[FIELD_COLOR],
        ),
    )


def log_learner_event(rec: rr.RecordingStream, t: float, text: str) -> None:
    rec.set_time(TIMELINE_TIME, duration=float(t))
    rec.log(LEARNER_EVENTS, rr.TextLog(text, level="INFO"))
