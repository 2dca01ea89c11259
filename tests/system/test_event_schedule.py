"""The real-time schedules end to end: a router, four agent processes and the allocator, `--schedule event|free`.

Each run completes its steps and its summary counts what the schedule does: the event schedule's
`late` per robot (robot-steps from the state the step before had used, each of a team robot, at most
one per step) and the agents' phase hints heard (every agent aligns to the grid, no hint ignored);
the free schedule sends no hint. No timing is asserted (the machine is shared): the figures of the
schedules are `mrta bench loop`'s.
"""

from __future__ import annotations

import json

import pytest

STEPS = 90  # 3 s


@pytest.mark.parametrize("schedule", ["event", "free"])
def test_a_realtime_run_on_each_schedule_completes_and_counts(schedule, tmp_path, router, mrta_child):
    from mrta.config import load_scenario
    from mrta.launch.supervisor import require_ready

    ep, _ = router
    robots = load_scenario("exp1").robot_ids
    zen = ["--connect", ep]
    agents = [mrta_child(["agent", "--id", r, "--scenario", "exp1", "--realtime"] + zen, f"agent {r}") for r in robots]
    require_ready(agents, 120)
    alloc = mrta_child(
        [
            "allocator",
            "--scenario",
            "exp1",
            "--mode",
            "baseline",
            "--realtime",
            "--schedule",
            schedule,
            "--steps",
            str(STEPS),
            "--out",
            str(tmp_path),
        ]
        + zen,
        "allocator",
    )
    assert alloc.proc.wait(180) == 0, alloc.stderr[-3000:]
    assert f"real time ({schedule} schedule)" in alloc.stderr
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["steps"] == STEPS and summary["interrupted"] is False
    events = summary["allocator_events"]
    stats = []
    for a in agents:
        a.stop()
        stats.append(a.stats)
    print(
        schedule,
        "late",
        events.get("late"),
        "overruns",
        events["overruns"],
        "phase heard/moves/moved",
        [(s["phase_heard"], s["phase_moves"], round(s["phase_moved_s"], 4)) for s in stats if s],
    )
    assert all(s is not None and s["applied"] > 0 for s in stats), [a.stderr[-1000:] for a in agents]
    assert all(s["phase_ignored"] == 0 for s in stats)
    if schedule == "event":
        late = events["late"]
        assert set(late) <= set(robots) and all(0 <= n <= STEPS for n in late.values()), late
        assert all(s["phase_heard"] > 0 for s in stats), stats
    else:
        assert "late" not in events
        assert all(s["phase_heard"] == 0 and s["phase_moves"] == 0 for s in stats), stats
