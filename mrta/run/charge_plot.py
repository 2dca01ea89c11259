"""charges.png: each robot's battery charge over a run, shaded while it holds a charge task, and each work task's
energy (the least V among its holders) against its threshold (docs/method.md sec. 13). Drawn for a run whose
trace has the charge column."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from mrta.run.persistence import THRESHOLD
from mrta.run.plot_style import held_intervals, new_figure, robot_ids, save_figure, task_colors
from mrta.run.trace import robot_series


def task_energy(data: dict, tid: str) -> tuple:
    """(t (steps,), the least V among the robots holding task `tid` per step, nan where nobody holds it)."""
    steps, first = np.unique(data["step"], return_index=True)
    index = {k: i for i, k in enumerate(steps.tolist())}
    least = np.full(len(steps), np.inf)
    held = data["task"] == tid
    rows = np.array([index[k] for k in data["step"][held].tolist()], dtype=int)
    np.minimum.at(least, rows, data["energy"][held])
    least[~np.isfinite(least)] = np.nan
    return data["t"][first], least


def plot_charges(scenario, data: dict, path, title: str | None = None) -> Path:
    """Top: the charge (J) of every robot with a battery, its charging spans shaded; bottom: the tasks' energies."""
    stations = [t.id for t in scenario.tasks if t.kind == "charge"]
    work = [t.id for t in scenario.tasks if t.kind != "charge"]
    colors = task_colors(scenario.task_ids)
    fig = new_figure(8.0, 6.0)
    top, bottom = fig.subplots(2, 1, sharex=True, height_ratios=[3, 2])
    for rid in robot_ids(scenario, data):
        rs = robot_series(data, rid)
        if not np.isfinite(rs["charge"]).any():
            continue
        (line,) = top.plot(rs["t"], rs["charge"], lw=1.4, label=rid)
        for a, b, tid in held_intervals(rs["task"]):
            if tid in stations:
                top.axvspan(rs["t"][a], rs["t"][min(b, len(rs["t"]) - 1)], color=line.get_color(), alpha=0.12, lw=0)
    top.axhline(0.0, color="#aa0000", lw=1.0, ls="--", label="empty")
    top.set_ylabel("charge (J)")
    top.set_ylim(bottom=min(-2.0, float(np.nanmin(data["charge"])) - 2.0))
    top.legend(fontsize=8, ncol=5, loc="upper right")
    top.set_title(title or f"{scenario.name}: battery charges (shaded: at or on the way to a station)")
    for tid in work:
        t, e = task_energy(data, tid)
        bottom.plot(t, e, lw=1.2, color=colors.get(tid), label=tid)
    bottom.axhline(THRESHOLD, color="#555555", lw=1.0, ls=":", label=f"threshold {THRESHOLD:g} m²")
    bottom.set_yscale("log")
    bottom.set_ylabel("task energy (m²)")
    bottom.set_xlabel("t (s)")
    bottom.legend(fontsize=8, ncol=4, loc="upper right")
    return save_figure(fig, path)
