"""A flood's cost, paired within one run: the flooder is on for `half` s and off for `half` s in turn, and the
team's rates in the on halves are compared with those in the off halves of the same run (the same processes,
the same load on the machine within a second: what another job on a shared host does to the run cancels out).
"""

from __future__ import annotations

from mrta.sim.lazy import np


def flooded_time(t0: float, half: float, t1: float) -> float:
    """Seconds of [t0, t1) in on halves (those starting at t0 + 2 k half)."""
    n, into = divmod(max(0.0, t1 - t0), half)
    return n // 2 * half + (into if int(n) % 2 == 0 else half)


def phase_of(t: float, t0: float, half: float, t1: float) -> tuple[str, int] | None:
    """("on" | "off", the half's index) of time t, None outside [t0, t1)."""
    if not t0 <= t < t1:
        return None
    n = int((t - t0) // half)
    return ("off" if n % 2 else "on"), n


def phase_rates(hook: dict, records: dict, flood: dict, warmup: float) -> dict:
    """{"on" | "off": {"allocator_rate_hz", "steps", "rate_hz_by_robot"}} over the measured window.

    The allocator's rate is 1 / the mean period between steps in the same half; a robot's, that rate times the
    share of the half's steps whose command to it arrived (records: {robot: {"rx": [(seq, time)]}})."""
    t0, half, t1 = flood["flood_t0"], flood["flood_half_s"], flood["flood_t1"]
    arrived = {(rid, int(seq)) for rid, rec in records.items() for seq, _ in rec.get("rx", ())}
    base = float(hook["t0"])
    periods: dict = {"on": [], "off": []}
    got: dict = {"on": {}, "off": {}}
    steps = {"on": 0, "off": 0}
    prev = None
    for s in hook["steps"]:
        t = base + s["t"]
        ph = phase_of(t, t0, half, t1) if s["t"] >= warmup else None
        if ph is not None:
            steps[ph[0]] += 1
            for i, rid in enumerate(s["ids"]):
                got[ph[0]][rid] = got[ph[0]].get(rid, 0) + ((rid, s["seq0"] + i) in arrived)
            if prev is not None and prev[0] == ph:
                periods[ph[0]].append(t - prev[1])
        prev = (ph, t) if ph is not None else None
    out = {}
    for name in ("on", "off"):
        rate = 1.0 / float(np.mean(periods[name])) if periods[name] else 0.0
        n = max(1, steps[name])
        out[name] = {
            "allocator_rate_hz": rate,
            "steps": steps[name],
            "rate_hz_by_robot": {r: rate * k / n for r, k in sorted(got[name].items())},
        }
    return out


def on_off_ratio(phases: dict, others: list) -> float:
    """The team's rate with the flood on over that with it off: the smaller of the allocator's ratio and the
    slowest other robot's (robots in `others`)."""
    on, off = phases["on"], phases["off"]
    ratios = [on["allocator_rate_hz"] / off["allocator_rate_hz"]] if off["allocator_rate_hz"] > 0 else [0.0]
    for r in others:
        a, b = on["rate_hz_by_robot"].get(r, 0.0), off["rate_hz_by_robot"].get(r, 0.0)
        ratios.append(a / b if b > 0 else 0.0)
    return min(ratios)
