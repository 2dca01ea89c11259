"""The figures of scripted faults, from what the launcher observed: pure functions (docs/faults.md).

Inputs, every time on the launcher host's monotonic clock (one clock for every process of a host, network
namespaces included): `Observed`, what the launcher's own zenoh session received (per robot its states,
the allocations, the receipt times of `psi`); the agents' exit stats (`stats {json}` lines, one per life
of a robot: when it stopped, was commanded again, applied a stale command); and per fault when the
launcher performed it (`at`) and when it was over (`end`). Per fault it computes, in seconds (None where
it does not apply or did not happen), `stop`, `drop`, `reassign`, `recover`, `stale_applied` and `stall`,
each defined in docs/faults.md's table of figures. A robot whose states around its stop were not received
(a router restart) has no `stop` figure, only its window in `stop_unseen_by_robot`; after a restart only
what arrives once the new process is ready counts toward `recover`.
"""

from __future__ import annotations

import bisect
from dataclasses import dataclass, field

GAP_PERIODS = 2.5  # a robot's states further apart than this many of its periods: some were not received
STALL_WINDOW = 10.0  # s after a fault's end over which its stall is measured (or up to the next fault)
FIGURES = ("stop", "drop", "reassign", "recover", "stale_applied", "stall")


@dataclass
class Observed:
    """What the launcher's session received, stamped with its monotonic clock at receipt."""

    states: dict = field(default_factory=dict)  # robot -> [(rx, t, moving)]
    allocs: list = field(default_factory=list)  # [(rx, robots tuple, top tuple)]
    psi: list = field(default_factory=list)  # [rx]


def _first(times, since: float, until: float = float("inf")):
    """The first of sorted `times` in [since, until), or None."""
    k = bisect.bisect_left(times, since)
    return times[k] if k < len(times) and times[k] < until else None


def _stops_from_states(rows: list, since: float, until: float) -> list:
    """Zero-velocity onsets seen in a robot's states, mapped to the launcher's clock by the offset of its own
    clock (the smallest receipt-minus-t of the states received in the 2 s before `since`): (onset, hidden from)
    per onset, hidden from the previous state's time when states between were not received (the launcher's
    session lost them, e.g. through a router restart), so the onset is only known to lie in (hidden from, onset]:
    the first state heard stopped is not when the robot stopped. Else hidden from is None."""
    before = [(rx - t, t) for rx, t, _ in rows if since - 2.0 <= rx < since]
    if not before:
        return []
    offset = min(before)[0]
    steps = sorted(b - a for (_, a), (_, b) in zip(before, before[1:]) if b > a)
    gap = GAP_PERIODS * (steps[len(steps) // 2] if steps else 0.1)  # periods of its own clock
    out, moving, prev = [], True, None
    for _rx, t, mv in rows:
        sent = t + offset
        if sent >= since - 1.0 and sent < until and moving and not mv:
            hidden = prev + offset if prev is not None and t - prev > gap else None
            out.append((sent, hidden))
        moving, prev = mv, t
    return out


def _robot_stop(robot: str, stats: dict | None, obs: Observed, at: float, until: float):
    """When the robot was at zero velocity after `at` (0 if it already was), or None; (lo, hi) when only its
    states tell and they were not received around its stop (the onset lies in between). From its agent's
    stats (the robot's own view) when the life it was in at `at` reported them, else from its states."""
    life = next(((a, b) for a, b in (stats or {}).get("lives", []) if a <= at <= b), None)
    if life is not None:
        stops, resumes = stats.get("stops_at", []), stats.get("resumes_at", [])
        last_stop = max([s for s in stops if life[0] <= s < at], default=None)
        last_resume = max([r for r in resumes if life[0] <= r < at], default=None)
        if last_resume is None or (last_stop is not None and last_stop > last_resume):
            return 0.0  # at rest at the fault: not commanded yet in this life, or stopped since
        first = _first(sorted(stops), at, until)
    else:
        onsets = [(s, h) for s, h in _stops_from_states(obs.states.get(robot, []), at, until) if s >= at]
        if onsets and onsets[0][1] is not None:
            return (max(onsets[0][1], at) - at, onsets[0][0] - at)
        first = onsets[0][0] if onsets else None
    return None if first is None else first - at


def _stall(allocs: list, since: float, until: float):
    """The longest gap between consecutive allocation receipts over [since, until] (the gaps straddling
    either end count up to that end); None when no allocation came after `since`."""
    times = [rx for rx, _, _ in allocs]
    k = bisect.bisect_left(times, since)
    inside = [t for t in times[k:] if t <= until]
    if not inside:
        return None
    edges = ([times[k - 1]] if k > 0 else [since]) + inside
    return max(b - a for a, b in zip(edges, edges[1:])) if len(edges) > 1 else 0.0


def fault_figures(
    fault,
    at: float | None,
    end: float | None,
    next_at: float,
    obs: Observed,
    agent_stats: dict,
    expected: list,
    realtime: bool,
    fresh_from: float | None = None,
) -> dict:
    """One fault's figures (see the module docstring). `agent_stats`: robot -> its stats (all its lives
    merged); `expected`: the robots that should be in the team after this fault; `next_at`: the next
    fault's `at` (or the end of the observation); `fresh_from`: when a restarted process was ready
    (evidence of recovery counts from then; recover is still measured from `end`)."""
    row = {
        "fault": fault.label(),
        "t": fault.t,
        "process": fault.process,
        "action": fault.action,
        "performed": at is not None,
        **{k: None for k in FIGURES},
    }
    if at is None:
        return row
    end = at if end is None else end
    since = end if fresh_from is None else max(end, fresh_from)  # evidence of recovery from here on
    allocs = [a for a in obs.allocs if a[0] >= at]
    victim = fault.process if fault.process not in ("allocator", "learner", "router") else None
    if victim is not None:
        drop = next((rx for rx, robots, _ in allocs if victim not in robots), None)
        row["drop"] = None if drop is None else drop - at
        before = [a for a in obs.allocs if a[0] < at and victim in a[1]]
        if before:
            _, robots, top = before[-1]
            task = top[robots.index(victim)]
            holders = {r for r, m in zip(robots, top) if m == task} | {victim}
            if task:
                hit = next(
                    (rx for rx, rs, tp in allocs if any(m == task and r not in holders for r, m in zip(rs, tp))), None
                )
                row["reassign"] = None if hit is None else hit - at
        if fault.action != "kill":
            back = next((rx for rx, robots, _ in obs.allocs if rx >= since and victim in robots), None)
            row["recover"] = None if back is None else back - end
    elif fault.process == "learner":
        if fault.action != "kill":
            back = _first(sorted(obs.psi), since)
            row["recover"] = None if back is None else back - end
    else:  # the allocator or the router: every robot has to stop, then the team has to resume
        if realtime:
            stops = [_robot_stop(r, agent_stats.get(r), obs, at, next_at) for r in expected]
            unseen = {r: s for r, s in zip(expected, stops) if isinstance(s, tuple)}
            stops = [None if isinstance(s, tuple) else s for s in stops]
            row["stop"] = None if not stops or any(s is None for s in stops) else max(stops)
            row["stop_by_robot"] = dict(zip(expected, stops))
            if unseen:  # its stop not seen: within (lo, hi] s of the fault, not at the first state heard
                row["stop_unseen_by_robot"] = unseen
        if fault.action != "kill":
            whole = next((rx for rx, robots, _ in obs.allocs if rx >= since and set(expected) <= set(robots)), None)
            if whole is not None:
                moving = [whole]
                for r in expected:
                    st = agent_stats.get(r)
                    stop = None if st is None else _first(sorted(st.get("stops_at", [])), at, next_at)
                    if stop is not None:  # its own resume after its own stop: no launcher's read lag in it
                        moving.append(_first(sorted(st.get("resumes_at", [])), max(stop, end), next_at))
                row["recover"] = None if any(m is None for m in moving) else max(moving) - end
    reported = [st for st in agent_stats.values() if st is not None]
    if reported:
        row["stale_applied"] = sum(1 for st in reported for s in st.get("stale_applied_at", []) if at <= s < next_at)
    row["stall"] = _stall(obs.allocs, at, min(next_at, end + STALL_WINDOW))
    return row


def merge_stats(stats_list: list) -> dict:
    """robot -> its agents' stats merged over its lives (a restarted robot has several)."""
    out: dict = {}
    for st in stats_list:
        if not st or "robot" not in st:
            continue
        m = out.setdefault(
            st["robot"],
            {"stops_at": [], "resumes_at": [], "stale_applied_at": [], "stale_applied": 0, "stale": 0, "lives": []},
        )
        if "started_at" in st and "ended_at" in st:
            m["lives"] = sorted(m["lives"] + [(st["started_at"], st["ended_at"])])
        for k in ("stops_at", "resumes_at", "stale_applied_at"):
            m[k] = sorted(m[k] + list(st.get(k, [])))
        m["stale_applied"] += int(st.get("stale_applied", 0))
        m["stale"] += int(st.get("stale", 0))
    return out


def fault_table(rows: list, stream=None) -> str:
    """The fault table (stop, drop, re-assign, recover, stale applied, stall), one line per fault
    (mrta.run.tables.render: styled on a terminal, plain ASCII otherwise)."""
    from mrta.run.tables import render

    def fmt(v):
        return "-" if v is None else (str(v) if isinstance(v, int) else f"{v:.3f}")

    head = ("fault", "stop s", "drop s", "re-assign s", "recover s", "stale applied", "stall s")
    cells = [(r["fault"] + ("" if r["performed"] else " (not performed)"), *(fmt(r[k]) for k in FIGURES)) for r in rows]
    return render(head, cells, left=1, stream=stream)
