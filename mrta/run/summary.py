"""summary.json: the figures of one run, measured from its trace (the same ones the tests check)."""
from __future__ import annotations

import numpy as np

from mrta.run.trace import energy_sum_series, own_task_specialization, robot_series

# A robot "reaches" a specialization of zero below this value (1% of its range: the MIQP
# often hands the robot another task a few steps before s is clipped at exactly 0).
S_ZERO = 1e-2
ENERGY_THRESHOLD = 1e-3  # sum over robots of energy^2 that counts as "tasks completed"


def task_changes(data: dict, robot: str) -> list:
    """[(t, old task, new task)] every time the robot's top task changes."""
    rs = robot_series(data, robot)
    idx = np.flatnonzero(rs["task"][1:] != rs["task"][:-1]) + 1
    return [(float(rs["t"][k]), str(rs["task"][k - 1]), str(rs["task"][k])) for k in idx]


def zero_hits(data: dict, robot: str) -> list:
    """Times at which the robot's specialization for the task it was holding falls to ~0.

    The MIQP sees the fallen value at once and usually hands the robot another
    task in that same step, so the fall is read on the task held the step before.
    """
    rs = robot_series(data, robot)
    held = rs["task"][:-1]
    s_now = np.array([rs[f"s_{tid}"][k + 1] if tid else np.nan for k, tid in enumerate(held)])
    low = np.nan_to_num(s_now, nan=1.0) <= S_ZERO
    was_low = np.concatenate([[False], low[:-1]]) & (held == np.concatenate([[held[0]], held[:-1]]))
    return [float(rs["t"][k + 1]) for k in np.flatnonzero(low & ~was_low)]


def takeover_time(data: dict, robot: str, robot_ids) -> float | None:
    """First time another robot holds the task `robot` held at the start (None if never)."""
    first = robot_series(data, robot)["task"][0]
    best = None
    for other in robot_ids:
        if other == robot:
            continue
        rs = robot_series(data, other)
        k = np.flatnonzero(rs["task"] == first)
        if k.size and (best is None or rs["t"][k[0]] < best):
            best = float(rs["t"][k[0]])
    return best


def first_time_below(t: np.ndarray, e: np.ndarray, threshold: float) -> float | None:
    """First time after which the series stays below threshold to the end (None if it never does)."""
    above = np.flatnonzero(e >= threshold)
    if above.size == 0:
        return float(t[0])
    k = above[-1] + 1
    return float(t[k]) if k < len(t) else None


def summarize(result, wall_time: float) -> dict:
    sc = result.scenario
    data = result.trace.arrays()
    t, e = energy_sum_series(data)
    focus = sc.focus_robot
    solve_ms = np.array(result.solve_times) * 1e3
    return {
        "scenario": sc.name, "mode": result.mode, "seed": result.seed, "steps": sc.steps, "dt": sc.dt,
        "duration_s": sc.duration, "robots": sc.robot_ids, "tasks": sc.task_ids,
        "energy_sum": {"definition": "sum over robots of ||p - goal_task||^4 (squared task energies)",
                       "initial": float(e[0]), "final": float(e[-1]), "min": float(e.min()),
                       "threshold": ENERGY_THRESHOLD,
                       "stays_below_threshold_from_s": first_time_below(t, e, ENERGY_THRESHOLD)},
        "focus_robot": {"id": focus, "zero_hits_s": zero_hits(data, focus),
                        "task_changes": task_changes(data, focus),
                        "min_own_task_specialization": float(np.nanmin(own_task_specialization(data, focus)[1])),
                        "initial_task_taken_over_at_s": takeover_time(data, focus, sc.robot_ids)},
        "task_changes": {rid: len(task_changes(data, rid)) for rid in sc.robot_ids},
        "safety": dict(result.violations, filter_fallbacks=result.filter_fallbacks),
        "allocator_events": result.events,
        "solver": {"statuses": result.statuses, "median_ms": float(np.median(solve_ms)),
                   "p99_ms": float(np.percentile(solve_ms, 99)), "max_ms": float(solve_ms.max())},
        "timing_s": {k: round(v, 4) for k, v in result.timing.items()},
        "wall_time_s": wall_time,
        "realtime_factor": sc.duration / wall_time if wall_time > 0 else None,
        "nan_in_trace": bool(any(np.isnan(v).any() for k, v in data.items()
                                 if not k.startswith("_") and v.dtype.kind == "f")),
    }
