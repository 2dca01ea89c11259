"""The viewer's latency from two records on one host clock: the team's stamps (each second, the wall-clock time
w of a step at run time t, in the recording: viz.CLOCK) and the viewer's own time updates (the browser's wall
clock b when the view first showed run time >= t).

A stamp's latency is b - w: from the moment the team took the step to the moment the viewer showed it. A stamp
the viewer never showed while it was watched is `unseen` (a latency of at least the watch's end - w). Pure
functions of plain data (tested against a brute-force reference); reading the recording needs rerun.
"""

from __future__ import annotations

import bisect
import math

TARGET_S = 1.0  # what the team logs reaches the viewer within 1 s (issue 24)


def stamps_from_recording(path, entity: str) -> list[tuple[float, float]]:
    """[(run time t in s, wall clock w in s)] of the scalar entity's rows in an .rrd, sorted by t."""
    from rerun.chunk import RrdReader

    out = []
    for chunk in RrdReader(str(path)).stream().to_chunks():
        if chunk.entity_path.lstrip("/") != entity or chunk.is_static:
            continue
        batch = chunk.to_record_batch()
        times = batch.column("sim_time").cast("int64").to_pylist()  # ns (a timedelta would round to us)
        values = batch.column("Scalars:scalars").to_pylist()
        out += [(t / 1e9, v[0]) for t, v in zip(times, values) if t is not None and v]
    return sorted(out)


def volume_from_recording(path, timeline: str = "sim_time") -> dict:
    """What a recording holds per second of run time: messages (chunks: what the viewer ingests one by one), rows
    and kB, temporal only (static content is sent once), and the entities that carried them."""
    from rerun.chunk import RrdReader

    chunks = rows = size = 0
    entities, last = set(), 0.0
    for chunk in RrdReader(str(path)).stream().to_chunks():
        if chunk.is_static:
            continue
        batch = chunk.to_record_batch()
        chunks, rows, size = chunks + 1, rows + batch.num_rows, size + batch.nbytes
        entities.add(chunk.entity_path)
        if timeline in batch.schema.names:
            last = max([last] + [t / 1e9 for t in batch.column(timeline).cast("int64").to_pylist() if t is not None])
    per = 1.0 / last if last > 0 else math.nan
    return {
        "messages_per_s": chunks * per,
        "rows_per_s": rows * per,
        "kb_per_s": size * per / 1e3,
        "entities": len(entities),
        "run_s": last,
    }


def shown_times(events: list) -> list[tuple[float, float]]:
    """[(browser wall clock s, run time s shown)] of the viewer's time updates, in arrival order, from
    [[browser ms, event]] (event: the viewer's {type, time in ns})."""
    out = []
    for ms, event in events:
        if isinstance(event, dict) and event.get("type") in ("time_update", "timeline_change"):
            if isinstance(event.get("time"), (int, float)):
                out.append((ms / 1000.0, event["time"] / 1e9))
    return out


def latencies(stamps: list, shown: list) -> list[float | None]:
    """Per stamp (t, w): b - w for the first update b that showed run time >= t, or None (never shown)."""
    # The latest time shown so far, as a running maximum: an update showing t' >= t shows t too.
    walls: list[float] = []
    reached: list[float] = []
    for b, s in shown:
        if not reached or s > reached[-1]:
            walls.append(b)
            reached.append(s)
    out: list[float | None] = []
    for t, w in stamps:
        i = bisect.bisect_left(reached, t)
        out.append(walls[i] - w if i < len(reached) else None)
    return out


def percentile(values: list[float], q: float) -> float:
    """The q-quantile (0..1) by linear interpolation between order statistics; NaN for no values."""
    if not values:
        return math.nan
    xs = sorted(values)
    pos = q * (len(xs) - 1)
    lo = int(math.floor(pos))
    hi = min(lo + 1, len(xs) - 1)
    return xs[lo] + (xs[hi] - xs[lo]) * (pos - lo)


def figures(stamps: list, shown: list, watched_from: float, watched_to: float) -> dict:
    """The latency figures over the stamps taken while the viewer was up (wall clock in [watched_from,
    watched_to]): count, p50, p95, max of the shown ones, the unseen count, and PASS when every one was shown
    within TARGET_S."""
    measured = [(t, w) for t, w in stamps if watched_from <= w <= watched_to]
    lat = latencies(measured, shown)
    seen = [x for x in lat if x is not None]
    unseen = sum(x is None for x in lat)
    worst = max(seen, default=math.nan)
    if unseen:
        worst = max(worst if seen else 0.0, max(watched_to - w for (_, w), x in zip(measured, lat) if x is None))
    # shown before it was logged: another process's time ran ahead of the team's steps (an allocator behind
    # real time), so the view's time says nothing of the team's stamps
    ahead = sum(x < -TARGET_S for x in seen)
    return {
        "stamps": len(measured),
        "ahead": ahead,
        "p50_s": percentile(seen, 0.5),
        "p95_s": percentile(seen, 0.95),
        "max_s": worst,
        "unseen": unseen,
        "pass": bool(measured) and unseen == 0 and ahead == 0 and worst <= TARGET_S,
    }
