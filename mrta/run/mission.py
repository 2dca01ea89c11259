"""summary.json's account of a live mission: per task its life (added, done, cancelled) and who held it when."""

from __future__ import annotations

from dataclasses import replace

import numpy as np


def holder_intervals(data: dict) -> dict:
    """{task id: [[robot, from s, to s], ...]}: each run of steps in which a robot held the task (to: its last
    step's t), in order of start. Rows sorted once by robot, then step: a run ends where either changes (one
    pass over the trace: comparing every row with each robot in turn took seconds at 1000 robots)."""
    if not len(data["robot"]):
        return {}
    names, code = np.unique(data["robot"].astype(str), return_inverse=True)
    order = np.lexsort((data["step"], code))  # stable: rows of one step keep their order
    code, task, t = code[order], data["task"][order], data["t"][order]
    new = np.ones(len(order), dtype=bool)
    new[1:] = (code[1:] != code[:-1]) | (task[1:] != task[:-1])
    starts = np.flatnonzero(new)
    out: dict = {}
    for a, b in zip(starts.tolist(), (np.append(starts[1:], len(order)) - 1).tolist()):
        if task[a]:
            out.setdefault(str(task[a]), []).append([str(names[code[a]]), float(t[a]), float(t[b])])
    return {tid: sorted(v, key=lambda h: (h[1], h[0])) for tid, v in out.items()}


def mission_summary(allocator, trace) -> dict:
    """{task id: {kind, state, pi_star, added_at, done_at, cancelled_at, holders}} for every task of the run."""
    data = trace.arrays()
    holders = holder_intervals(data) if len(data["step"]) else {}
    out = {}
    for info in allocator.tasks():
        out[info.id] = {
            "kind": info.kind,
            "state": info.state,
            "pi_star": info.pi_star,
            "added_at": info.added_at,
            "done_at": info.ended_at if info.state == "done" else None,
            "cancelled_at": info.ended_at if info.state == "cancelled" else None,
            "holders": holders.get(info.id, []),
        }
    return out


def mission_scenario(scenario, allocator):
    """The scenario with every task its run had (added ones too, in order of addition): what the plots, the
    recording and summary.json draw and list."""
    return replace(scenario, tasks=tuple(e.spec for e in allocator.mission.entries.values()))


def with_guests(scenario, guests: dict, trace):
    """The scenario with the robots that joined beyond its list (docs/missions.md sec. 4; {id: kind}), each at its
    first pose in the trace (one that never stepped: at the origin), so summary.json and the plots list them."""
    from mrta.config.scenario import RobotSpec

    data = trace.arrays()
    robots = list(scenario.robots)
    for rid, kind in guests.items():
        rows = np.flatnonzero(data["robot"] == rid) if len(data["step"]) else np.array([], dtype=int)
        x, y, theta = (float(np.nan_to_num(data[c][rows[0]])) if len(rows) else 0.0 for c in ("x", "y", "theta"))
        robots.append(RobotSpec(rid, kind, x, y, theta))
    return replace(scenario, robots=tuple(robots))


def mission_events(timeline) -> dict:
    """The allocator events a scenario's timeline adds: what was applied, and what was refused with its reason."""
    if not (timeline.applied or timeline.refused):
        return {}
    return {
        "mission_events": [{"t": t, "op": op, "id": i} for t, op, i in timeline.applied],
        "mission_events_refused": [{"t": t, "op": op, "id": i, "reason": r} for t, op, i, r in timeline.refused],
    }
