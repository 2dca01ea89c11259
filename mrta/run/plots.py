"""Static figures of a run (PNG): the arena with trajectories, the energy sum, a robot's specialization.

The paper's Figs. 2 and 3 in three panels: the setup with the robots' paths (left),
the sum of squared task energies over time (middle), the focus robot's
specialization for the task it holds (right); `plot_comparison` puts the robust
and baseline runs side by side. Input is the dict `mrta.run.trace.load_trace` returns.

Matplotlib is used through `Figure` objects only (no pyplot, no global backend
switch), and imported lazily: `task_colors` is shared with `mrta.run.viz`, which
must stay light to import.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from mrta.run.arena_plot import draw_arena, plot_arena
from mrta.run.plot_style import (
    MAX_STRIPS,
    NAMED_COLORS,
    NO_TASK_COLOR,
    REGION_COLOR,
    caption,
    held_intervals,
    new_figure,
    robot_ids,
    run_style,
    save_figure,
    task_colors,
)
from mrta.run.trace import energy_sum_series, own_task_specialization, robot_series

__all__ = ["NAMED_COLORS", "NO_TASK_COLOR", "REGION_COLOR", "draw_arena", "held_intervals", "plot_arena", "task_colors"]


_SUPERSCRIPT = str.maketrans("-0123456789", "⁻⁰¹²³⁴⁵⁶⁷⁸⁹")


def _pow10(value, _pos=None) -> str:
    if value <= 0:
        return ""
    e = math.log10(value)
    if abs(e - round(e)) > 1e-6:
        return ""
    return "1" if round(e) == 0 else ("10" if round(e) == 1 else "10" + str(int(round(e))).translate(_SUPERSCRIPT))


def _energy_floor(series: list) -> float:
    peak = max((float(np.nanmax(v)) for _, v in series if len(v)), default=1.0)
    return 10.0 ** math.floor(math.log10(max(peak, 1e-12) * 1e-8))  # a round power of ten


def draw_energy(ax, runs: dict, threshold=None, log=True) -> None:
    series = [energy_sum_series(d) for d in runs.values()]
    floor = _energy_floor(series) if log else None
    for k, (label, (t, e)) in enumerate(zip(runs, series)):
        style = run_style(label, k)
        y = np.maximum(e, floor) if log else e
        final = float(e[-1]) if len(e) else float("nan")
        ax.plot(t, y, linewidth=1.8, label=f"{label} (final {final:.2g})", **style)
        tc, ec = energy_sum_series(runs[label], counted_only=True)
        if np.any(np.abs(ec - e) > 1e-3 * np.maximum(e, floor or 0.0)):
            # robots whose s fell to 0 everywhere still hold a task; without them the
            # curve shows how the tasks the team counts on are being completed
            ax.plot(
                tc,
                np.maximum(ec, floor) if log else ec,
                linewidth=1.4,
                linestyle="--",
                color=style["color"],
                label=f"{label}, robots with s > 0 (final {float(ec[-1]):.2g})",
            )
    if threshold is not None:
        ax.axhline(threshold, color="#555555", linestyle="--", linewidth=1.0, label=f"threshold {threshold:g}")
    if log:
        from matplotlib.ticker import FuncFormatter, LogLocator, NullLocator

        ax.set_yscale("log")
        # plain-text tick labels (10⁻⁶): matplotlib's default mathtext ones cost ~0.5 s a figure
        ax.yaxis.set_major_locator(LogLocator(base=10, numticks=12))
        ax.yaxis.set_major_formatter(FuncFormatter(_pow10))
        ax.yaxis.set_minor_locator(NullLocator())
        ax.set_ylim(bottom=floor * 0.3)
        # said in the legend, not on the plot, where the curves resting on it would cross the words
        ax.axhline(
            floor, color="#999999", linestyle=":", linewidth=1.0, label=f"floor {floor:.1g} (smaller: drawn on it)"
        )
    ax.set_xlabel("t [s]")
    ax.set_ylabel("Σᵢ Vᵢ²  [m⁴],  Vᵢ = ‖pᵢ − goalᵢ‖²")
    ax.grid(True, which="major", alpha=0.3)
    ax.legend(fontsize=9)


def plot_energy(runs: dict, path, title=None, threshold=None, log=True) -> Path:
    """Sum over robots of energy^2 vs time, one line per run label; log y with a floor ~1e-8 x the peak."""
    fig = new_figure(7.0, 4.0)
    ax = fig.add_subplot()
    draw_energy(ax, runs, threshold=threshold, log=log)
    ax.set_title(title or "sum of squared task energies")
    caption(fig, runs)
    return save_figure(fig, path)


# ---- specialization --------------------------------------------------------------------------


def _task_strip(sax, t, held, colors: dict, label: str) -> None:
    """The task `held` over time `t` as coloured spans on a thin axis, named `label` on its left."""
    span = (t[-1] - t[0]) if len(t) > 1 else 1.0
    for a, b, tid in held_intervals(held):
        t0 = t[a]
        t1 = t[b] if b < len(t) else t[-1] + (t[-1] - t[-2] if len(t) > 1 else 1.0)
        sax.axvspan(t0, t1, color=colors.get(tid, NO_TASK_COLOR), alpha=0.8, linewidth=0)
        if (t1 - t0) > 0.025 * span:
            sax.text(
                (t0 + t1) / 2,
                0.5,
                tid or "none",
                ha="center",
                va="center",
                fontsize=8,
                color="white",
                fontweight="bold",
            )
    sax.set_yticks([0.5])
    sax.set_yticklabels([label], fontsize=8)
    sax.set_ylim(0, 1)
    sax.tick_params(axis="y", length=0)
    for spine in ("top", "right", "left"):
        sax.spines[spine].set_visible(False)


def strip_rows(runs: dict, robot: str) -> list:
    """(run label, robot id) of every task strip, per run: the focus robot, then (MAX_STRIPS - 1 at most) the
    other robots that ever held a task the focus robot held: where a take-over of its task can be seen."""
    rows = []
    for label, d in runs.items():
        mine = set(robot_series(d, robot)["task"].tolist()) - {""}
        others = [
            r
            for r in dict.fromkeys(d["robot"].tolist())
            if r != robot and mine & set(robot_series(d, r)["task"].tolist())
        ]
        rows += [(label, r) for r in [robot, *others[: MAX_STRIPS - 1]]]
    return rows


def draw_specialization(ax, strip_axes, runs: dict, robot: str, task_ids=None) -> None:
    """The robot's s for its held task per run on `ax`; a task strip per robot and run on `strip_axes`
    (strip_rows' order), so a take-over of the focus robot's task shows as the colour moving to another strip."""
    all_tids = list(task_ids or [])
    for d in runs.values():
        all_tids += [t for t in d.get("_tasks", []) if t not in all_tids]
    colors = task_colors(all_tids)
    t_max = 0.0
    for k, (label, d) in enumerate(runs.items()):
        style = run_style(label, k)
        t, s = own_task_specialization(d, robot)
        if len(t):
            t_max = max(t_max, float(t[-1]))
        ax.plot(t, s, linewidth=1.8, label=label, **style)
        for a, _, _ in held_intervals(robot_series(d, robot)["task"])[1:]:  # reallocations: dotted lines
            ax.axvline(t[a], color=style["color"], linestyle=":", linewidth=1.2, alpha=0.6, zorder=1)
    several = len(runs) > 1
    for sax, (label, rid) in zip(strip_axes, strip_rows(runs, robot)):
        rs = robot_series(runs[label], rid)
        _task_strip(sax, rs["t"], rs["task"], colors, f"{label}: {rid}" if several else rid)
    ax.set_ylim(-0.03, 1.05)
    ax.set_xlim(0, t_max if t_max > 0 else 1)
    ax.set_ylabel(f"s of {robot} for its task")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=9, loc="lower left")
    for sax in strip_axes[:-1]:
        sax.tick_params(labelbottom=False)
    strip_axes[-1].set_xlabel("t [s]   (strips: task held by each robot; dotted lines: reallocations)")


def plot_specialization(runs: dict, robot: str, path, title=None, task_ids=None) -> Path:
    """The robot's specialization for the task it holds vs time, one line per run, task strips below."""
    n = len(strip_rows(runs, robot))
    fig = new_figure(7.0, 3.6 + 0.3 * n)
    gs = fig.add_gridspec(1 + n, 1, height_ratios=[6] + [0.6] * n, hspace=0.05)
    ax = fig.add_subplot(gs[0])
    strips = [fig.add_subplot(gs[1 + k], sharex=ax) for k in range(n)]
    ax.tick_params(labelbottom=False)
    draw_specialization(ax, strips, runs, robot, task_ids)
    ax.set_title(title or f"specialization of {robot} for the task it holds")
    caption(fig, runs)
    return save_figure(fig, path)


# ---- bundles -----------------------------------------------------------------------------------


def _focus(scenario, data) -> str:
    if scenario.focus_robot:
        return scenario.focus_robot
    return robot_ids(scenario, data)[0]


def plot_run(scenario, data, out_dir, label) -> list:
    """arena.png, energy.png, specialization.png of one run in out_dir (and heads.png: the head counts;
    charges.png: the batteries)."""
    from mrta.run.heads_plot import has_heads, plot_heads

    out = Path(out_dir)
    focus = _focus(scenario, data)
    title = f"{scenario.name} ({label}): robots per task"
    heads = [plot_heads(scenario, data, out / "heads.png", title)] if has_heads(scenario) else []
    if "charge" in data:  # a run with batteries (docs/method.md sec. 13)
        from mrta.run.charge_plot import plot_charges

        heads.append(plot_charges(scenario, data, out / "charges.png"))
    return heads + [
        plot_arena(scenario, data, out / "arena.png", f"{scenario.name} ({label}): paths, colour = task held"),
        plot_energy({label: data}, out / "energy.png", f"{scenario.name} ({label}): sum of squared task energies"),
        plot_specialization(
            {label: data},
            focus,
            out / "specialization.png",
            f"{scenario.name} ({label}): specialization of {focus}",
            scenario.task_ids,
        ),
    ]


def plot_comparison(scenario, runs: dict, out_dir) -> list:
    """energy_comparison.png, specialization_comparison.png, arena_comparison.png for several runs."""
    out = Path(out_dir)
    first = next(iter(runs.values()))
    focus = _focus(scenario, first)
    paths = [
        plot_energy(runs, out / "energy_comparison.png", f"{scenario.name}: sum of squared task energies"),
        plot_specialization(
            runs,
            focus,
            out / "specialization_comparison.png",
            f"{scenario.name}: specialization of {focus} for its task",
            scenario.task_ids,
        ),
    ]
    n = len(runs)
    fig = new_figure(6.4 * n + 1.6, 4.4)
    axes = [fig.add_subplot(1, n, k + 1) for k in range(n)]
    for k, (ax, (label, d)) in enumerate(zip(axes, runs.items())):
        draw_arena(ax, scenario, d, title=label, legend=(k == n - 1))
    fig.suptitle(f"{scenario.name}: paths of the output points (colour = task held)")
    paths.append(save_figure(fig, out / "arena_comparison.png"))
    return paths
