"""What every figure of a run shares: the task and run colours, the robot kinds' line styles, figure setup.

Light to import (no matplotlib at import time): mrta.run.viz and the ROS 2 team's markers take their colours
from here too.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from mrta.run.summary import SWITCH_BACK_STEPS
from mrta.sim.kinds import ROBOT_KINDS

DPI = 120

# Task colours: tab10 without brown (the disturbance regions) and grey (no task).
TASK_PALETTE = [
    "#1f77b4",
    "#ff7f0e",
    "#2ca02c",
    "#d62728",
    "#9467bd",
    "#e377c2",
    "#17becf",
    "#bcbd22",
    "#393b79",
    "#637939",
]
# A task named after a colour is drawn in it (exp2's "orange" and "blue").
NAMED_COLORS = {
    "blue": "#1f77b4",
    "orange": "#ff7f0e",
    "green": "#2ca02c",
    "red": "#d62728",
    "purple": "#9467bd",
    "pink": "#e377c2",
    "cyan": "#17becf",
    "olive": "#bcbd22",
}
NO_TASK_COLOR = "#7f7f7f"
REGION_COLOR = "#8c564b"
# Run styles: fixed for the two modes, so every figure draws "robust" the same way.
RUN_STYLES = {"robust": dict(color="#111111", linestyle="-"), "baseline": dict(color="#c51b7d", linestyle="-")}
RUN_PALETTE = ["#111111", "#c51b7d", "#4d9221", "#2166ac", "#e08214"]
# a new-task mark only where the robot then held the task this many steps (a switch-back's flip draws none)
MARK_HELD_STEPS = SWITCH_BACK_STEPS
MAX_STRIPS = 6  # task strips per run under the specialization plot
GOAL_RADIUS = 0.07  # m, the disc drawn at a task's goal (plots and the Rerun view)


def kind_linestyle(kind: str):
    """The path line style of a robot kind (mrta.sim.kinds: its style), solid for an unknown one."""
    cls = ROBOT_KINDS.get(kind)
    return cls.style.linestyle if cls is not None else "-"


def kind_label(kind: str) -> str:
    cls = ROBOT_KINDS.get(kind)
    return cls.style.label if cls is not None else str(kind)


def task_colors(task_ids) -> dict:
    """{task id: '#rrggbb'}; the same for every figure and for the Rerun viewer."""
    out, used = {}, set()
    for tid in task_ids:
        named = NAMED_COLORS.get(str(tid).lower())
        if named and named not in used:
            out[tid] = named
            used.add(named)
    free = [c for c in TASK_PALETTE if c not in used]
    k = 0
    for tid in task_ids:
        if tid not in out:
            out[tid] = free[k % len(free)] if free else TASK_PALETTE[k % len(TASK_PALETTE)]
            k += 1
    return out


def hex_to_rgb(color: str) -> tuple:
    c = color.lstrip("#")
    return tuple(int(c[i : i + 2], 16) for i in (0, 2, 4))


def run_style(label: str, index: int) -> dict:
    return dict(RUN_STYLES.get(label, dict(color=RUN_PALETTE[index % len(RUN_PALETTE)], linestyle="-")))


def held_intervals(tasks: np.ndarray) -> list:
    """[(start, stop, task)] index ranges of constant held task (stop exclusive)."""
    out = []
    n = len(tasks)
    if n == 0:
        return out
    change = np.flatnonzero(tasks[1:] != tasks[:-1]) + 1
    bounds = np.concatenate([[0], change, [n]])
    for a, b in zip(bounds[:-1], bounds[1:]):
        out.append((int(a), int(b), tasks[a]))
    return out


# ---- figure helpers ------------------------------------------------------------------------


def new_figure(w: float, h: float):
    from matplotlib.figure import Figure

    return Figure(figsize=(w, h), dpi=DPI, layout="constrained")


BASELINE_CAPTION = (
    "baseline: once every specialization is 0 the slacks cost nothing, so u = 0 and robots on a slope "
    "drift downhill: the baseline law's own behaviour (docs/method.md sec. 9), not a fault"
)


def caption(fig, runs: dict) -> None:
    """A figure with a baseline run says why its energy may stay up (issue 11: the baseline freezes)."""
    if "baseline" in runs:
        fig.supxlabel(BASELINE_CAPTION, fontsize=7, color="#555555", wrap=True)


def save_figure(fig, path) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    for ax in fig.axes:  # what is drawn inside an axes does not move the layout: skip its bounding boxes
        for artist in (*ax.lines, *ax.texts, *ax.patches, *ax.collections):  # (100 robots: ~2 s a figure)
            artist.set_in_layout(False)
    fig.savefig(path, dpi=DPI)
    return path


def robot_kinds(scenario, data) -> dict:
    kinds = {r.id: r.kind for r in scenario.robots} if scenario is not None else {}
    for rid, kind in zip(data["robot"], data["kind"] if "kind" in data else []):
        kinds.setdefault(rid, kind)
    return kinds


def robot_ids(scenario, data) -> list:
    ids = list(scenario.robot_ids) if scenario is not None else []
    for rid in dict.fromkeys(data["robot"].tolist()):
        if rid not in ids:
            ids.append(rid)
    return [r for r in ids if np.any(data["robot"] == r)]


def task_ids_of(scenario, data) -> list:
    ids = list(scenario.task_ids) if scenario is not None else []
    for tid in data.get("_tasks", []):
        if tid not in ids:
            ids.append(tid)
    return ids


# ---- arena -----------------------------------------------------------------------------------
