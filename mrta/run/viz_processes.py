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


def psi_path(robot: str) -> str:
    return f"{LEARNER_WORLD}/psi/{robot}"


def field_path(robot: str) -> str:
    return f"{LEARNER_WORLD}/field/{robot}"


LEARNER_EVENTS = f"{PROCESSES}/learner/events"


def _at(rec: rr.RecordingStream, step: int, t: float) -> None:
    if step >= 0:
        rec.set_time(TIMELINE_STEP, sequence=int(step))
    rec.set_time(TIMELINE_TIME, duration=float(t))


def log_agent_state(rec: rr.RecordingStream, robot: str, step: int, t: float, kind: str, x, u) -> None:
    """The pose the robot process measured and the input it applied."""
    _at(rec, step, t)
    x = np.asarray(x, dtype=float)
    rec.log(f"{agent_path(robot)}/pose", rr.Points2D([x[:2]], radii=[0.02], colors=[AGENT_COLOR]))
    cls = ROBOT_KINDS.get(kind)
    if cls is not None and cls.style.heading_arrow:
        th = x[cls.heading_index]
        rec.log(
            f"{agent_path(robot)}/heading",
            rr.Arrows2D(
                origins=[x[:2]], vectors=[HEADING_LENGTH * np.array([np.cos(th), np.sin(th)])], colors=[AGENT_COLOR]
            ),
        )
    names = cls.input_names if cls is not None else ("u1", "u2")
    for name, value in zip(names, u):
        rec.log(f"{agent_input_path(robot)}/{name}", rr.Scalars(float(value)))


def log_agent_event(rec: rr.RecordingStream, robot: str, step: int, t: float, text: str, level: str = "WARN") -> None:
    _at(rec, step, t)
    rec.log(agent_events_path(robot), rr.TextLog(f"{robot}: {text}", level=level))


def log_psi(rec: rr.RecordingStream, robot: str, step: int, t: float, x, vertices) -> None:
    """The learner's Psi box (its x, y extent) as a rectangle drawn at the robot's position."""
    _at(rec, step, t)
    v = np.asarray(vertices, dtype=float)[:, :2]
    lo, hi = v.min(axis=0), v.max(axis=0)
    centre = np.asarray(x, dtype=float)[:2] + PSI_SCALE * (lo + hi) / 2
    half = np.maximum(PSI_SCALE * (hi - lo) / 2, 1e-3)
    rec.log(psi_path(robot), rr.Boxes2D(centers=[centre], half_sizes=[half], colors=[PSI_COLOR]))
    # the name as a point's label: a box's label is placed in the box's own frame, which the arena's y-flip
    # mirrors (it showed "Psi r4" next to r1); a point's label sits at the point, as the robots' names do
    rec.log(
        f"{psi_path(robot)}/label",
        rr.Points2D([centre + np.array([0.0, half[1]])], radii=[0.001], colors=[PSI_COLOR], labels=[f"Psi {robot}"]),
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
