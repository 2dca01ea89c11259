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

from mrta.run.summary import SWITCH_BACK_STEPS
from mrta.run.trace import energy_sum_series, own_task_specialization, robot_series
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


def _new_figure(w: float, h: float):
    from matplotlib.figure import Figure

    return Figure(figsize=(w, h), dpi=DPI, layout="constrained")


BASELINE_CAPTION = (
    "baseline: once every specialization is 0 the slacks cost nothing, so u = 0 and robots on a slope "
    "drift downhill: the baseline law's own behaviour (docs/method.md sec. 9), not a fault"
)


def _caption(fig, runs: dict) -> None:
    """A figure with a baseline run says why its energy may stay up (issue 11: the baseline freezes)."""
    if "baseline" in runs:
        fig.supxlabel(BASELINE_CAPTION, fontsize=7, color="#555555", wrap=True)


def _save(fig, path) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    for ax in fig.axes:  # what is drawn inside an axes does not move the layout: skip its bounding boxes
        for artist in (*ax.lines, *ax.texts, *ax.patches, *ax.collections):  # (100 robots: ~2 s a figure)
            artist.set_in_layout(False)
    fig.savefig(path, dpi=DPI)
    return path


def _robot_kinds(scenario, data) -> dict:
    kinds = {r.id: r.kind for r in scenario.robots} if scenario is not None else {}
    for rid, kind in zip(data["robot"], data["kind"] if "kind" in data else []):
        kinds.setdefault(rid, kind)
    return kinds


def _robot_ids(scenario, data) -> list:
    ids = list(scenario.robot_ids) if scenario is not None else []
    for rid in dict.fromkeys(data["robot"].tolist()):
        if rid not in ids:
            ids.append(rid)
    return [r for r in ids if np.any(data["robot"] == r)]


def _task_ids(scenario, data) -> list:
    ids = list(scenario.task_ids) if scenario is not None else []
    for tid in data.get("_tasks", []):
        if tid not in ids:
            ids.append(tid)
    return ids


# ---- arena -----------------------------------------------------------------------------------


def draw_arena(ax, scenario, data, title=None, legend=True) -> None:
    """Arena, regions, tasks (goals; a moving goal's path and where it is at the run's end) and every
    robot's output-point path onto one Axes."""
    from matplotlib.collections import LineCollection
    from matplotlib.lines import Line2D
    from matplotlib.patches import Circle, Patch, Rectangle

    from mrta.sim.world import Arena

    arena = Arena()
    tids = _task_ids(scenario, data)
    colors = task_colors(tids)
    kinds = _robot_kinds(scenario, data)

    ax.add_patch(
        Rectangle(
            (arena.x_min, arena.y_min),
            arena.x_max - arena.x_min,
            arena.y_max - arena.y_min,
            fill=False,
            edgecolor="black",
            linewidth=1.5,
            zorder=1,
        )
    )
    for g in scenario.regions:
        x0, x1 = max(g.x_min, arena.x_min), min(g.x_max, arena.x_max)
        y0, y1 = max(g.y_min, arena.y_min), min(g.y_max, arena.y_max)
        ax.add_patch(
            Rectangle(
                (x0, y0),
                x1 - x0,
                y1 - y0,
                facecolor=REGION_COLOR,
                alpha=0.28,
                edgecolor=REGION_COLOR,
                linewidth=1.0,
                zorder=0,
            )
        )
        ax.text(
            (x0 + x1) / 2,
            y1 - 0.03,
            f"{g.id.replace('_', ' ')}\na = {g.a:g} m/s",
            ha="center",
            va="top",
            fontsize=8,
            color="#4a2b22",
            zorder=2,
        )

    t_end = float(np.max(data["t"])) if len(data["t"]) else 0.0
    goal_r = GOAL_RADIUS
    for spec in scenario.tasks:
        task, c = spec.task, colors[spec.id]
        path = task.path()
        if path is not None:  # a wide pale band under the robots' paths, which run along it
            ax.plot(path[:, 0], path[:, 1], color=c, linewidth=7.0, alpha=0.22, zorder=2, solid_capstyle="round")
        goal = task.marker(t_end)
        if goal is None:
            continue
        if task.moving:  # which way it goes: an arrow along its motion over the next second
            ahead = task.marker(t_end + 1.0)
            step = ahead - goal
            if np.linalg.norm(step) > 1e-9:
                ax.annotate(
                    "",
                    xy=goal + 0.16 * step / np.linalg.norm(step),
                    xytext=goal,
                    zorder=6,
                    arrowprops=dict(arrowstyle="-|>", color=c, linewidth=1.6),
                )
        ax.add_patch(Circle(goal, goal_r, facecolor=c, alpha=0.35, edgecolor=c, linewidth=2.0, zorder=3))
        label = f"{spec.id} (t = {t_end:.0f} s)" if task.moving else spec.id
        ax.text(
            goal[0],
            goal[1] - goal_r - 0.02,
            label,
            ha="center",
            va="top",
            fontsize=8,
            color=c,
            fontweight="bold",
            zorder=6,
        )

    # One collection per kind of mark (not one line per path piece): 100 robots' paths draw in a
    # fraction of the time and look the same.
    segs, seg_colors, seg_styles, new_task, new_colors, starts, ends, end_colors = [], [], [], [], [], [], [], []
    for rid in _robot_ids(scenario, data):
        rs = robot_series(data, rid)
        px, py, held = rs["px"], rs["py"], rs["task"]
        ls = kind_linestyle(kinds.get(rid, ""))
        for a, b, tid in held_intervals(held):
            stop = min(b + 1, len(px))  # join to the next interval's first point
            segs.append(np.column_stack([px[a:stop], py[a:stop]]))
            seg_colors.append(colors.get(tid, NO_TASK_COLOR))
            seg_styles.append(ls)
            if a > 0 and b - a >= MARK_HELD_STEPS:  # a reallocation that held: the robot got a new task here
                new_task.append((px[a], py[a]))
                new_colors.append(colors.get(tid, NO_TASK_COLOR))
        starts.append((px[0], py[0]))
        ends.append((px[-1], py[-1]))
        end_colors.append(colors.get(held[-1], NO_TASK_COLOR))
        east = px[0] > (arena.x_min + arena.x_max) / 2  # the name on the side away from the nearer wall
        ax.annotate(
            rid,
            (px[0], py[0]),
            xytext=(-6 if east else 6, 6),
            textcoords="offset points",
            ha="right" if east else "left",
            fontsize=9,
            fontweight="bold",
            zorder=9,
        )
    if segs:
        ax.add_collection(
            LineCollection(segs, colors=seg_colors, linestyles=seg_styles, linewidths=1.6, zorder=4, capstyle="round")
        )
    if new_task:
        ax.scatter(
            *np.array(new_task).T,
            marker="D",
            s=5**2,
            facecolors="white",
            edgecolors=new_colors,
            linewidths=1.5,
            zorder=7,
        )
    if starts:
        ax.scatter(
            *np.array(starts).T, marker="s", s=8**2, facecolors="white", edgecolors="black", linewidths=1.5, zorder=7
        )
        ax.scatter(*np.array(ends).T, marker="^", s=8**2, c=end_colors, edgecolors="black", zorder=8)

    ax.set_xlim(arena.x_min - 0.05, arena.x_max + 0.05)
    ax.set_ylim(arena.y_min - 0.05, arena.y_max + 0.05)
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.grid(True, alpha=0.2)
    if title:
        ax.set_title(title)
    if legend:
        handles = [
            Line2D(
                [],
                [],
                marker="o",
                linestyle="none",
                markersize=9,
                markerfacecolor=colors[t],
                markeredgecolor=colors[t],
                alpha=0.7,
                label=f"task {t}",
            )
            for t in tids
        ]
        present = sorted(set(kinds.get(r) for r in _robot_ids(scenario, data)), key=str)
        handles += [Line2D([], [], color="black", linestyle=kind_linestyle(k), label=kind_label(k)) for k in present]
        if any(spec.task.path() is not None for spec in scenario.tasks):
            handles.append(Line2D([], [], color="black", linewidth=7.0, alpha=0.22, label="moving goal's path"))
        handles += [
            Line2D([], [], marker="s", linestyle="none", color="black", markerfacecolor="white", label="start"),
            Line2D([], [], marker="^", linestyle="none", color="black", label="end"),
            Line2D([], [], marker="D", linestyle="none", markerfacecolor="white", color="black", label="new task"),
        ]
        if scenario.regions:
            handles.append(Patch(facecolor=REGION_COLOR, alpha=0.28, edgecolor=REGION_COLOR, label="disturbance"))
        ax.legend(
            handles=handles, loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8, frameon=False, borderaxespad=0.0
        )


def plot_arena(scenario, data, path, title=None) -> Path:
    fig = _new_figure(8.4, 4.6)
    ax = fig.add_subplot()
    draw_arena(ax, scenario, data, title or f"{scenario.name}: paths of the output points (colour = task held)")
    return _save(fig, path)


# ---- energy ----------------------------------------------------------------------------------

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
    fig = _new_figure(7.0, 4.0)
    ax = fig.add_subplot()
    draw_energy(ax, runs, threshold=threshold, log=log)
    ax.set_title(title or "sum of squared task energies")
    _caption(fig, runs)
    return _save(fig, path)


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
    fig = _new_figure(7.0, 3.6 + 0.3 * n)
    gs = fig.add_gridspec(1 + n, 1, height_ratios=[6] + [0.6] * n, hspace=0.05)
    ax = fig.add_subplot(gs[0])
    strips = [fig.add_subplot(gs[1 + k], sharex=ax) for k in range(n)]
    ax.tick_params(labelbottom=False)
    draw_specialization(ax, strips, runs, robot, task_ids)
    ax.set_title(title or f"specialization of {robot} for the task it holds")
    _caption(fig, runs)
    return _save(fig, path)


# ---- bundles -----------------------------------------------------------------------------------


def _focus(scenario, data) -> str:
    if scenario.focus_robot:
        return scenario.focus_robot
    return _robot_ids(scenario, data)[0]


def plot_run(scenario, data, out_dir, label) -> list:
    """arena.png, energy.png, specialization.png of one run in out_dir."""
    out = Path(out_dir)
    focus = _focus(scenario, data)
    return [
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
    fig = _new_figure(6.4 * n + 1.6, 4.4)
    axes = [fig.add_subplot(1, n, k + 1) for k in range(n)]
    for k, (ax, (label, d)) in enumerate(zip(axes, runs.items())):
        draw_arena(ax, scenario, d, title=label, legend=(k == n - 1))
    fig.suptitle(f"{scenario.name}: paths of the output points (colour = task held)")
    paths.append(_save(fig, out / "arena_comparison.png"))
    return paths
