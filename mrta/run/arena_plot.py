"""The arena figure of a run: the arena, the disturbance regions, the tasks and every robot's output-point path."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from mrta.run.plot_style import (
    GOAL_RADIUS,
    MARK_HELD_STEPS,
    NO_TASK_COLOR,
    REGION_COLOR,
    held_intervals,
    kind_label,
    kind_linestyle,
    new_figure,
    robot_ids,
    robot_kinds,
    save_figure,
    task_colors,
    task_ids_of,
)
from mrta.run.trace import robot_series


def draw_arena(ax, scenario, data, title=None, legend=True) -> None:
    """Arena, regions, tasks (goals; a moving goal's path and where it is at the run's end) and every
    robot's output-point path onto one Axes."""
    from matplotlib.patches import Rectangle

    from mrta.sim.world import Arena

    arena = getattr(scenario, "arena", None) or Arena()
    tids = task_ids_of(scenario, data)
    colors = task_colors(tids)
    kinds = robot_kinds(scenario, data)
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
    _draw_regions(ax, scenario, arena)
    _draw_tasks(ax, scenario, colors, float(np.max(data["t"])) if len(data["t"]) else 0.0)
    _draw_paths(ax, scenario, data, colors, kinds, arena)
    ax.set_xlim(arena.x_min - 0.05, arena.x_max + 0.05)
    ax.set_ylim(arena.y_min - 0.05, arena.y_max + 0.05)
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.grid(True, alpha=0.2)
    if title:
        ax.set_title(title)
    if legend:
        _legend(ax, scenario, data, tids, colors, kinds)


def _draw_regions(ax, scenario, arena) -> None:
    from matplotlib.patches import Rectangle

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


def _draw_tasks(ax, scenario, colors: dict, t_end: float) -> None:
    """Each task's goal where it is at the run's end; a moving goal's path and an arrow along its motion."""
    from matplotlib.patches import Circle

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


def _draw_paths(ax, scenario, data, colors: dict, kinds: dict, arena) -> None:
    """Every robot's path coloured by the task it held, its start, its end and where a new task held."""
    from matplotlib.collections import LineCollection

    # One collection per kind of mark (not one line per path piece): 100 robots' paths draw in a
    # fraction of the time and look the same.
    segs, seg_colors, seg_styles, new_task, new_colors, starts, ends, end_colors = [], [], [], [], [], [], [], []
    for rid in robot_ids(scenario, data):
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


def _legend(ax, scenario, data, tids: list, colors: dict, kinds: dict) -> None:
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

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
    present = sorted(set(kinds.get(r) for r in robot_ids(scenario, data)), key=str)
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
    fig = new_figure(8.4, 4.6)
    ax = fig.add_subplot()
    draw_arena(ax, scenario, data, title or f"{scenario.name}: paths of the output points (colour = task held)")
    return save_figure(fig, path)


# ---- energy ----------------------------------------------------------------------------------
