"""heads.png: each task's head count over a run (the robots holding it) against its [n_min, n_max], and the
robots holding none (docs/method.md sec. 12). Drawn for a scenario whose tasks have head counts or whose
team may idle."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from mrta.run.plot_style import NO_TASK_COLOR, new_figure, save_figure, task_colors


def has_heads(scenario) -> bool:
    """Whether the scenario's tasks bound their head counts or its robots may idle."""
    return bool(scenario.allow_idle or any(t.n_min or t.n_max >= 0 for t in scenario.tasks))


def head_counts(data: dict, task_ids) -> tuple:
    """(t (steps,), counts {task id or "": (steps,)}): the robots holding each task ("" none) per step."""
    steps, first = np.unique(data["step"], return_index=True)
    t = data["t"][first]
    index = {k: i for i, k in enumerate(steps.tolist())}
    rows = np.array([index[k] for k in data["step"].tolist()])
    counts = {}
    for tid in [*task_ids, ""]:
        counts[tid] = np.bincount(rows[data["task"] == tid], minlength=len(steps))
    return t, counts


def plot_heads(scenario, data: dict, path, title: str | None = None) -> Path:
    """One panel per task: its head count (steps) and the band [n_min, n_max]; the last: robots idle."""
    t, counts = head_counts(data, scenario.task_ids)
    colors = task_colors(scenario.task_ids)
    panels = [*scenario.tasks, None]
    fig = new_figure(7.0, 1.3 * len(panels) + 0.6)
    axes = fig.subplots(len(panels), 1, sharex=True)
    top = max(1, max(int(c.max()) for c in counts.values() if c.size)) + 1
    for ax, spec in zip(axes, panels):
        tid = spec.id if spec is not None else ""
        color = colors[tid] if spec is not None else NO_TASK_COLOR
        if spec is not None:
            hi = spec.n_max if spec.n_max >= 0 else len(scenario.robots)
            ax.axhspan(spec.n_min - 0.15, hi + 0.15, color=color, alpha=0.15, lw=0, label="[n_min, n_max]")
        ax.step(t, counts[tid], where="post", color=color, lw=1.8)
        ax.set_ylim(-0.3, top + 0.3)
        ax.set_ylabel(tid or "idle", rotation=0, ha="right", va="center")
        ax.grid(True, alpha=0.3)
    axes[-1].set_xlabel("t [s]")
    axes[0].legend(loc="upper right", fontsize=8, frameon=False)
    axes[0].set_title(title or "robots holding each task (band: its head counts)")
    return save_figure(fig, path)
