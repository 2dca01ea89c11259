"""The loop benchmark's flood verdict (mrta.bench.loop.perturb.compare, mrta.bench.loop.phases): the team's rates
with the flood on against off in the same run, the allocator's and the other robots'; the flooded robot's own rate
is not judged; the control flood's ratio and the flooder's share of the CPU are printed next to it."""

from __future__ import annotations

import pytest
from hypothesis import given
from hypothesis import strategies as st

from mrta.bench.loop.perturb import compare
from mrta.bench.loop.phases import flooded_time, phase_of, phase_rates

HALF, DT = 0.5, 1 / 30


def _phase(alloc: float, rates: dict) -> dict:
    return {"allocator_rate_hz": alloc, "steps": 100, "rate_hz_by_robot": rates}


def _run(on: dict, off: dict | None = None, alloc_on: float = 30.0, **cpu) -> dict:
    off = off or {r: 30.0 for r in on}
    return {
        "allocator_rate_hz": 30.0,
        "rate_hz_by_robot": off,
        "rate_hz_per_robot_mean": 30.0,
        "period_ms_p99": 40.0,
        "commands": 600,
        "commands_lost": 0,
        "flood_robot": "r1",
        "flood_rate_per_s": 20000.0,
        "phases": {"on": _phase(alloc_on, on), "off": _phase(30.0, off)},
        "cpu": {f"{k}_cores": v for k, v in cpu.items()},
    }


REF = {"allocator_rate_hz": 30.0, "period_ms_p99": 40.0, "cpu": {"bench_cores": 0.0, "router_cores": 0.02}}


def test_a_flood_that_slows_only_the_flooded_robot_passes():
    line = compare(REF, "member_flood", _run({"r1": 20.0, "r2": 30.0, "r3": 29.9}))
    assert line.endswith("PASS") and "r1 (flooded, not judged) 20.0 Hz" in line and "(r2 r3)" in line


def test_a_flood_that_slows_another_robot_or_the_allocator_misses():
    assert compare(REF, "member_flood", _run({"r1": 30.0, "r2": 30.0, "r3": 28.0})).endswith("MISS")
    assert compare(REF, "member_flood", _run({"r1": 30.0, "r2": 30.0, "r3": 30.0}, alloc_on=28.0)).endswith("MISS")


def test_the_control_flood_and_the_flooders_share_of_the_cpu_are_printed():
    control = _run({"r1": 30.0, "r2": 29.7, "r3": 30.0}, bench=0.05)
    flood = _run({"r1": 30.0, "r2": 29.0, "r3": 29.0}, bench=0.05, router=0.045, allocator=0.015)
    line = compare(REF, "flood", flood, control)
    assert line.endswith("PASS") and "0.967x (the control's 0.990x: 0.976x of it)" in line
    assert "flooder +0.100, router +0.050, allocator +0.030" in line
    assert "(the flooder 56 % of 0.180; its puts alone, the control's: 0.100)" in line
    fewer = _run({"r1": 30.0, "r2": 30.0}, bench=0.05, router=0.045, allocator=-0.1)  # less: noise, no share
    assert "allocator -0.200, agents +0.000 (the flooder 67 % of 0.150)" in compare(REF, "flood", fewer)


@given(st.floats(0.05, 5.0), st.floats(0.0, 50.0))
def test_the_time_flooded_is_the_on_halves_covered(half, span):
    ts = [(k + 0.5) * half / 16 for k in range(int(span / half * 16))]  # 16 points a half: counted, a reference
    count = sum(phase_of(t, 0.0, half, span)[0] == "on" for t in ts) * half / 16
    assert flooded_time(0.0, half, span) == pytest.approx(count, abs=half / 8 + 1e-9)


def _hook_and_records(slow_on: bool, drop_r3_on: bool):
    """An allocator stepping every DT (2 DT in the on halves when slow_on) for 4 s; r3's commands lost in the
    on halves when drop_r3_on."""
    steps, t, seq, k = [], 0.0, 0, 0
    rx: dict = {"r1": [], "r2": [], "r3": []}
    while t < 4.0:
        on = phase_of(t, 0.0, HALF, 4.0)[0] == "on"
        ids = ["r1", "r2", "r3"]
        steps.append({"k": k, "t": t, "ids": ids, "seq0": seq})
        for i, r in enumerate(ids):
            if not (drop_r3_on and on and r == "r3"):
                rx[r].append((seq + i, t + 0.005))
        seq, k, t = seq + 3, k + 1, t + (2 * DT if slow_on and on else DT)
    return {"t0": 0.0, "steps": steps}, {r: {"rx": v} for r, v in rx.items()}


def test_phase_rates_find_a_slower_allocator_and_a_robot_left_without_commands_in_the_on_halves():
    flood = {"flood_t0": 0.0, "flood_half_s": HALF, "flood_t1": 4.0}
    even = phase_rates(*_hook_and_records(False, False), flood, 0.0)
    assert even["on"]["allocator_rate_hz"] == pytest.approx(30.0) == even["off"]["allocator_rate_hz"]
    slow = phase_rates(*_hook_and_records(True, False), flood, 0.0)
    assert slow["on"]["allocator_rate_hz"] == pytest.approx(15.0) and slow["off"]["allocator_rate_hz"] == pytest.approx(
        30.0
    )
    dropped = phase_rates(*_hook_and_records(False, True), flood, 0.0)
    assert dropped["on"]["rate_hz_by_robot"]["r3"] == 0.0
    assert dropped["off"]["rate_hz_by_robot"]["r3"] == pytest.approx(30.0)
    assert dropped["on"]["rate_hz_by_robot"]["r2"] == pytest.approx(30.0)
