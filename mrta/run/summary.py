"""summary.json: the figures of one run, measured from its trace (the same ones the tests check)."""

from __future__ import annotations

import numpy as np

from mrta.run.trace import energy_sum_series, held_specialization, own_task_specialization, robot_series

# A robot "reaches" a specialization of zero below this value (1% of its range: the MIQP
# often hands the robot another task a few steps before s is clipped at exactly 0).
S_ZERO = 1e-2
ENERGY_THRESHOLD = 1e-3  # sum over robots of energy^2 that counts as "tasks completed"
SWITCH_BACK_STEPS = 10  # a task change undone within this many steps is a switch-back (allocation flipping)

# The claims of an exp1 online run (learned from no data), checked by tests/system/test_online.py on the
# deterministic embedded run and reported by `mrta bench online` for the real-time one.
ONLINE_DONE = 1e-3  # final energy sum: the tasks are completed ...
BASELINE_FACTOR = 100.0  # ... and at least this many times below the baseline's final sum (0.59)
FOCUS_TAIL_S = 30.0  # over the last 30 s of the run ...
FOCUS_TAIL_FLOOR = 0.5  # ... the focus robot holds its initial task with a specialization above this
MAX_FALLS = 2  # its specialization falls to ~0 in at most this many episodes (baseline: 3) ...
FALL_MERGE_S = 5.0  # (falls within 5 s of each other are one episode: the MIQP may swap back and forth)
LEARNED_BY_S = 60.0  # ... and never after this time


def task_changes(data: dict, robot: str) -> list:
    """[(t, old task, new task)] every time the robot's top task changes."""
    rs = robot_series(data, robot)
    idx = np.flatnonzero(rs["task"][1:] != rs["task"][:-1]) + 1
    return [(float(rs["t"][k]), str(rs["task"][k - 1]), str(rs["task"][k])) for k in idx]


def switch_backs(data: dict, robot: str, window: int = SWITCH_BACK_STEPS) -> list:
    """[(t, old task, new task)] of the robot's task changes undone within `window` steps.

    A change old -> new at step k is undone if the robot holds `old` again at some step in
    (k, k + window]: the allocation flipped between near-tied assignments and back, rather
    than handing the robot another task for good.
    """
    rs = robot_series(data, robot)
    task, step = rs["task"], rs["step"]
    out = []
    for k in np.flatnonzero(task[1:] != task[:-1]) + 1:
        later = (step > step[k]) & (step <= step[k] + window)
        if np.any(task[later] == task[k - 1]):
            out.append((float(rs["t"][k]), str(task[k - 1]), str(task[k])))
    return out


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


def fall_episodes(hits: list, merge_s: float = FALL_MERGE_S) -> list:
    """zero_hits grouped into episodes: [[t, ...], ...], hits within merge_s of the previous one joined."""
    out: list = []
    for t in hits:
        if out and t - out[-1][-1] <= merge_s:
            out[-1].append(t)
        else:
            out.append([t])
    return out


def online_claims(data: dict, focus: str, baseline_final: float | None = None) -> dict:
    """{claim: (measured value, holds)} of an online exp1 run (the thresholds above)."""
    _, e = energy_sum_series(data)
    rs = robot_series(data, focus)
    tail = rs["t"] >= rs["t"][-1] - FOCUS_TAIL_S
    _, s = own_task_specialization(data, focus)
    falls = fall_episodes(zero_hits(data, focus))
    out = {"final energy sum < 1e-3": (f"{e[-1]:.3g}", bool(e[-1] < ONLINE_DONE))}
    if baseline_final is not None:
        out["100x below the baseline"] = (
            f"{e[-1]:.3g} vs {baseline_final:.3g}",
            bool(e[-1] * BASELINE_FACTOR < baseline_final),
        )
    holds = bool(np.all(rs["task"][tail] == rs["task"][0]))
    s_tail = float(np.nanmin(s[tail])) if np.isfinite(s[tail]).any() else float("nan")
    out[f"{focus} holds its task, last {FOCUS_TAIL_S:g} s"] = (holds, holds)
    out[f"{focus} s over the last {FOCUS_TAIL_S:g} s > {FOCUS_TAIL_FLOOR}"] = (
        round(s_tail, 3),
        bool(s_tail > FOCUS_TAIL_FLOOR),
    )
    out[f"<= {MAX_FALLS} falls of s, all before {LEARNED_BY_S:g} s"] = (
        [round(ep[0], 1) for ep in falls],
        len(falls) <= MAX_FALLS and all(ep[-1] < LEARNED_BY_S for ep in falls),
    )
    return out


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


def _switch_backs(data: dict, robot_ids) -> dict:
    per = {rid: len(switch_backs(data, rid)) for rid in robot_ids}
    return {
        "definition": f"task changes undone within {SWITCH_BACK_STEPS} steps",
        "window_steps": SWITCH_BACK_STEPS,
        "total": sum(per.values()),
        "per_robot": per,
    }


def summarize(result, wall_time: float) -> dict:
    sc = result.scenario
    data = result.trace.arrays()
    t, e = energy_sum_series(data)
    focus = sc.focus_robot
    solve_ms = np.array(result.solve_times) * 1e3
    return {
        "scenario": sc.name,
        "mode": result.mode,
        "seed": result.seed,
        "steps": sc.steps,
        "steps_done": len(result.solve_times),  # fewer than steps: stopped (Ctrl-C, SIGTERM)
        "dt": sc.dt,
        "duration_s": sc.duration,
        "robots": sc.robot_ids,
        "tasks": sc.task_ids,
        "energy_sum": {
            "definition": "sum over robots of ||p - goal_task||^4 (squared task energies)",
            "initial": float(e[0]),
            "final": float(e[-1]),
            "min": float(e.min()),
            "threshold": ENERGY_THRESHOLD,
            "stays_below_threshold_from_s": first_time_below(t, e, ENERGY_THRESHOLD),
        },
        "focus_robot": {
            "id": focus,
            "zero_hits_s": zero_hits(data, focus),
            "task_changes": task_changes(data, focus),
            "min_own_task_specialization": float(np.nanmin(own_task_specialization(data, focus)[1])),
            "initial_task_taken_over_at_s": takeover_time(data, focus, sc.robot_ids),
        },
        "task_changes": {rid: len(task_changes(data, rid)) for rid in sc.robot_ids},
        "switch_backs": _switch_backs(data, sc.robot_ids),
        "safety": dict(result.violations, filter_fallbacks=result.filter_fallbacks),
        "allocator_events": result.events,
        **({"online_learning": result.learner} if getattr(result, "learner", None) else {}),
        **({"mission": result.tasks} if getattr(result, "tasks", None) else {}),
        **({"persistence": _persistence(sc, data)} if "charge" in data else {}),
        "solver": {
            "statuses": result.statuses,
            "median_ms": float(np.median(solve_ms)),
            "p99_ms": float(np.percentile(solve_ms, 99)),
            "max_ms": float(solve_ms.max()),
        },
        "timing_s": {k: round(v, 4) for k, v in result.timing.items()},
        "wall_time_s": wall_time,
        "realtime_factor": sc.duration / wall_time if wall_time > 0 else None,
        # an s_<task> column is nan where the task was not active (docs/missions.md); nowhere else
        "nan_in_trace": bool(
            any(np.isnan(v).any() for k, v in data.items() if not k.startswith(("_", "s_")) and v.dtype.kind == "f")
            or np.isnan(held_specialization(data)[data["task"] != ""]).any()
        ),
    }


def _persistence(sc, data: dict) -> dict:
    """mrta.run.persistence's figures: charges per robot, each work task's steps above its threshold."""
    from mrta.run.persistence import persistence

    stations = [t.id for t in sc.tasks if t.kind == "charge"]
    return persistence(data, [t.id for t in sc.tasks if t.kind != "charge"], stations)
