"""The fault figures (mrta/launch/fault_report.py) on made-up observations: each figure is what its definition says."""

import pytest

from mrta.config import FaultSpec
from mrta.launch.fault_report import Observed, fault_figures, fault_table, merge_stats

DT = 0.033


def allocs(t0, t1, robots, top, dt=DT):
    n = int(round((t1 - t0) / dt))
    return [(t0 + k * dt, tuple(robots), tuple(top)) for k in range(n)]


def test_robot_kill_drop_and_reassign():
    before = allocs(0.0, 10.0, ["r1", "r2", "r3"], ["t1", "t1", "t2"])
    dropped = allocs(10.05, 11.0, ["r1", "r2"], ["t1", "t1"])
    taken = allocs(11.0, 12.0, ["r1", "r2"], ["t1", "t2"])  # r2 takes r3's task t2
    obs = Observed(allocs=before + dropped + taken)
    row = fault_figures(FaultSpec(10.0, "r3", "kill"), 10.0, 10.0, 20.0, obs, {}, ["r1", "r2"], True)
    assert row["drop"] == pytest.approx(0.05) and row["reassign"] == pytest.approx(1.0)
    assert row["recover"] is None and row["stop"] is None and row["stale_applied"] is None
    assert row["stall"] == pytest.approx(10.05 - before[-1][0])


def test_robot_stop_recovers_when_it_is_back_in_an_allocation():
    obs = Observed(
        allocs=allocs(0.0, 5.0, ["r1", "r2"], ["t1", "t2"])
        + allocs(5.5, 7.2, ["r1"], ["t1"])
        + allocs(7.2, 9.0, ["r1", "r2"], ["t1", "t2"])
    )
    row = fault_figures(FaultSpec(5.0, "r2", "stop", 2.0), 5.0, 7.0, 20.0, obs, {}, ["r1"], True)
    assert row["drop"] == pytest.approx(0.5) and row["recover"] == pytest.approx(0.2)
    assert row["reassign"] is None  # nobody else took t2


def test_allocator_stop_stop_recover_and_stale_from_the_agents_stats():
    obs = Observed(allocs=allocs(0.0, 3.0, ["r1", "r2"], ["t1", "t2"]) + allocs(4.02, 6.0, ["r1", "r2"], ["t1", "t2"]))
    stats = merge_stats(
        [
            {
                "robot": "r1",
                "started_at": 0.0,
                "ended_at": 100.0,
                "stops_at": [3.09],
                "resumes_at": [0.5, 4.05],
                "stale_applied_at": [4.03, 99.0],
            },
            {
                "robot": "r2",
                "started_at": 0.0,
                "ended_at": 100.0,
                "stops_at": [1.0, 3.1],
                "resumes_at": [0.5, 2.0, 4.1],
                "stale_applied_at": [],
            },
        ]
    )
    row = fault_figures(FaultSpec(3.0, "allocator", "stop", 1.0), 3.0, 4.0, 10.0, obs, stats, ["r1", "r2"], True)
    assert row["stop"] == pytest.approx(0.1) and row["stop_by_robot"]["r1"] == pytest.approx(0.09)
    assert row["recover"] == pytest.approx(0.1)  # the last robot commanded again, after the first whole allocation
    assert row["stale_applied"] == 1  # 99.0 is after the next fault
    assert row["stall"] == pytest.approx(4.02 - obs.allocs[len(allocs(0.0, 3.0, [], [])) - 1][0])


def test_a_robot_already_stopped_counts_zero_and_one_that_never_stops_makes_stop_none():
    obs = Observed(allocs=allocs(0.0, 3.0, ["r1", "r2"], ["t1", "t2"]))
    stats = merge_stats(
        [
            {"robot": "r1", "started_at": 0.0, "ended_at": 20.0, "stops_at": [2.5], "resumes_at": [1.0]},
            {"robot": "r2", "started_at": 0.0, "ended_at": 20.0, "stops_at": [], "resumes_at": [1.0]},
            {"robot": "r3", "started_at": 2.0, "ended_at": 20.0, "stops_at": [], "resumes_at": []},
        ]
    )
    row = fault_figures(FaultSpec(3.0, "router", "kill"), 3.0, 3.0, 10.0, obs, stats, ["r1", "r2", "r3"], True)
    # r1 stopped before the fault, r3 never commanded in its life yet: both at rest; r2 never stopped
    assert row["stop_by_robot"] == {"r1": 0.0, "r2": None, "r3": 0.0} and row["stop"] is None
    assert row["recover"] is None and row["stall"] is None  # no allocation after a router kill


@pytest.mark.parametrize("stats", [{}, {"r1": {"lives": [(150.0, 160.0)], "stops_at": [155.0]}}])
def test_stop_from_the_robots_own_states_when_no_agent_reports(stats):
    """A remote robot, or one whose life at the fault was killed (its stats are a later life's): its state t
    (own clock, offset 100 s) maps to the launcher's clock by the smallest receipt-minus-t before the fault;
    the first state with u == 0 after the fault is its stop."""
    rows = [(100.0 + k * DT + 0.004, k * DT, True) for k in range(100)]  # moving, 4 ms latency
    rows += [(100.0 + k * DT + 0.004, k * DT, False) for k in range(100, 120)]  # stopped from t = 3.3
    obs = Observed(states={"r1": rows}, allocs=allocs(100.0, 103.0, ["r1"], ["t1"]))
    row = fault_figures(FaultSpec(3.0, "allocator", "kill"), 103.2, 103.2, 110.0, obs, stats, ["r1"], True)
    assert row["stop"] == pytest.approx(100 * DT - 3.2 + 0.004)


def test_learner_restart_recovers_at_the_first_psi_and_lockstep_has_no_stop():
    obs = Observed(psi=[1.0, 2.0, 9.5, 9.6], allocs=allocs(0.0, 12.0, ["r1"], ["t1"]))
    row = fault_figures(FaultSpec(5.0, "learner", "restart"), 5.0, 5.0, 20.0, obs, {}, ["r1"], True)
    assert row["recover"] == pytest.approx(4.5) and row["stall"] == pytest.approx(DT)
    row = fault_figures(FaultSpec(5.0, "allocator", "stop", 1.0), 5.0, 6.0, 20.0, obs, {}, ["r1"], False)
    assert row["stop"] is None and "stop_by_robot" not in row


def test_after_a_restart_only_what_comes_once_the_new_process_is_ready_counts():
    """A psi of the killed learner still in flight (5.01) is no recovery; the new one's first (9.5) is,
    measured from the kill."""
    obs = Observed(psi=[4.9, 5.01, 9.5], allocs=allocs(0.0, 12.0, ["r1"], ["t1"]))
    row = fault_figures(FaultSpec(5.0, "learner", "restart"), 5.0, 5.0, 20.0, obs, {}, ["r1"], True, fresh_from=8.0)
    assert row["recover"] == pytest.approx(4.5)
    robot = Observed(
        allocs=allocs(0.0, 5.1, ["r1", "r2"], ["t1", "t2"])
        + allocs(5.1, 7.0, ["r1"], ["t1"])
        + allocs(7.0, 9.0, ["r1", "r2"], ["t1", "t2"])
    )
    row = fault_figures(FaultSpec(5.0, "r2", "restart"), 5.0, 5.0, 20.0, robot, {}, ["r1"], True, fresh_from=6.5)
    assert row["recover"] == pytest.approx(2.0) and row["drop"] == pytest.approx(0.1, abs=0.04)


def test_a_router_restart_recovers_even_when_its_ready_line_is_read_after_the_robots_resumed():
    """On a loaded host the launcher reads the new router's ready line (fresh_from) late: the robots' own
    resumes after their own stops still count, so the team's recovery is measured, not lost."""
    obs = Observed(allocs=allocs(0.0, 3.0, ["r1", "r2"], ["t1", "t2"]) + allocs(4.0, 9.0, ["r1", "r2"], ["t1", "t2"]))
    stats = merge_stats(
        [
            {"robot": "r1", "started_at": 0.0, "ended_at": 9.0, "stops_at": [3.05], "resumes_at": [4.05]},
            {"robot": "r2", "started_at": 0.0, "ended_at": 9.0, "stops_at": [3.04], "resumes_at": [0.2, 4.1]},
        ]
    )
    row = fault_figures(
        FaultSpec(3.0, "router", "restart"), 3.0, 3.0, 9.0, obs, stats, ["r1", "r2"], True, fresh_from=4.5
    )
    # the first whole allocation heard once the router is ready
    assert row["recover"] == pytest.approx(4.5 - 3.0, abs=DT)
    stats["r2"]["resumes_at"] = [0.2]  # r2 never resumed after its stop: no recovery
    row = fault_figures(
        FaultSpec(3.0, "router", "restart"), 3.0, 3.0, 9.0, obs, stats, ["r1", "r2"], True, fresh_from=4.5
    )
    assert row["recover"] is None


def test_a_fault_not_performed_has_no_figures_and_the_table_says_so():
    row = fault_figures(FaultSpec(50.0, "r1", "kill"), None, None, 60.0, Observed(), {}, [], True)
    assert not row["performed"] and all(row[k] is None for k in ("stop", "drop", "recover", "stall"))
    text = fault_table([row])
    assert "r1 kill at 50 s (not performed)" in text and "stale applied" in text.splitlines()[0]


def test_a_stop_hidden_by_a_router_restart_is_not_the_first_stopped_state_heard():
    """A remote robot (no stats) whose states the launcher's session lost while the router restarted: it stopped
    0.02 s after the fault by its own view, but the first state heard, stopped, was sent 1.07 s after it. The
    report said 1.078 s; the onset is unknown within the gap, so its stop is None with the window kept."""
    rows = [(100.0 + k * DT + 0.004, k * DT, True) for k in range(100)]  # moving until the router goes
    rows += [(100.0 + k * DT + 0.004, k * DT, False) for k in range(130, 150)]  # heard again, stopped
    obs = Observed(states={"r1": rows}, allocs=allocs(100.0, 103.0, ["r1"], ["t1"]))
    at = 100.0 + 99 * DT + 0.01
    row = fault_figures(FaultSpec(3.0, "router", "restart"), at, at, 110.0, obs, {}, ["r1"], True)
    assert row["stop"] is None and row["stop_by_robot"] == {"r1": None}
    lo, hi = row["stop_unseen_by_robot"]["r1"]
    assert lo == 0.0 and hi == pytest.approx(130 * DT + 0.004 - 99 * DT - 0.01)
    stats = {"r1": {"lives": [(90.0, 120.0)], "stops_at": [at + 0.02], "resumes_at": [95.0]}}  # its own view
    row = fault_figures(FaultSpec(3.0, "router", "restart"), at, at, 110.0, obs, stats, ["r1"], True)
    assert row["stop"] == pytest.approx(0.02) and "stop_unseen_by_robot" not in row
