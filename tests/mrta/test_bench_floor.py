"""The loop bench's floor: bare zenoh processes, their figures, and the team judged as ratios to them."""

from __future__ import annotations

import pytest

from mrta.bench.loop.floor import analyse_floor, cpu_per_period, floor_targets, run_floor


def test_floor_figures_pair_each_command_with_its_state():
    dt = 0.1
    robots = {
        "a": {"puts": [(k, k * dt) for k in range(10)], "rx": [(k, k * dt + 0.002) for k in range(10)]},
        # b's state of period 7 came late: that period's step answered its state 6 again
        "b": {
            "puts": [(k, k * dt) for k in range(10)],
            "rx": [(k if k != 7 else 6, k * dt + 0.002) for k in range(10)],
        },
    }
    f = analyse_floor(robots, dt, warmup_steps=2, steps=10)
    assert f["unanswered"] == 1  # b's period 7
    assert f["latency_ms_p99"] > 50.0  # the state answered a period late (102 ms) shows in the tail
    assert f["latency_ms_p50"] == pytest.approx(2.0)  # every other answer 2 ms after its state
    assert f["rate_hz_per_robot_min"] == pytest.approx(8 / 0.8)
    # with the echo's records (k, states in, start, last put): each latency split at the echo's start
    echo = {"sent": [(k, 2, k * dt + 0.0008, k * dt + 0.0009) for k in range(10)]}
    f = analyse_floor(robots, dt, warmup_steps=2, steps=10, echo=echo)
    assert f["age_ms_p50"] == pytest.approx(0.8) and f["reaction_ms_p50"] == pytest.approx(1.2)
    assert f["echo_ms_p50"] == pytest.approx(0.1)


def _team(n, p50, p99, rate, lost=0):
    return {
        "scenario": f"team{n}",
        "robots": n,
        "dt": 0.033,
        "latency_ms_p50": p50,
        "latency_ms_p99": p99,
        "rate_hz_per_robot_min": rate,
        "commands_lost": lost,
    }


def test_sixteen_robots_pass_within_the_margins_of_their_floor():
    floor = {"latency_ms_p50": 3.0, "latency_ms_p99": 20.0, "rate_hz_per_robot_min": 30.3}
    assert floor_targets(_team(16, 4.9, 24.0, 30.3), floor)[-1].startswith("PASS")
    assert floor_targets(_team(16, 5.1, 24.0, 30.3), floor)[-1].startswith("MISS")  # p50 beyond floor + 2 ms
    assert floor_targets(_team(16, 4.0, 24.5, 30.3), floor)[-1].startswith("MISS")  # p99 beyond 1.2x
    assert floor_targets(_team(16, 4.0, 20.0, 25.0), floor)[-1].startswith("MISS")  # rate not held


def test_sixty_four_robots_are_judged_by_the_slowest_robots_rate_and_losses():
    floor = {"latency_ms_p50": 30.0, "latency_ms_p99": 90.0, "rate_hz_per_robot_min": 10.0}
    assert floor_targets(_team(64, 90, 300, 9.0), floor)[-1].startswith("PASS")
    assert floor_targets(_team(64, 90, 300, 8.9), floor)[-1].startswith("MISS")
    assert floor_targets(_team(64, 90, 300, 9.5, lost=3), floor)[-1].startswith("MISS")
    assert floor_targets(_team(64, 1, 1, 30), {})[0].startswith("MISS")  # no floor measured: never a PASS


def test_cpu_per_period_puts_each_process_of_the_team_next_to_its_floor_counterpart():
    # 16 agents using 0.8 cores are 1.65 ms of CPU each per 33 ms period; 16 floor robots using 0.08, 0.165 ms
    team = dict(_team(16, 5, 20, 30), cpu={"agents_cores": 0.8, "allocator_cores": 0.3, "router_cores": 0.1})
    floor = {"latency_ms_p50": 3.0, "latency_ms_p99": 20.0, "rate_hz_per_robot_min": 30.3}
    floor["cpu"] = {"robots_cores": 0.08, "echo_cores": 0.01, "router_cores": 0.05}
    line = cpu_per_period(team, floor)
    assert "a robot's process 1.65 ms vs floor 0.17" in line
    assert "the allocator 9.90 vs the echo 0.33" in line and "the router 3.30 vs 1.65" in line
    assert "(all 39.60 vs 4.62 ms a period)" in line
    assert "nan" in cpu_per_period(team, {})  # no floor figures: said, not invented
    assert any("CPU per period" in t for t in floor_targets(team, floor))


def test_a_floor_runs_with_bare_zenoh_processes_only():
    f = run_floor(["r1", "r2"], dt=0.05, duration=1.0, warmup=0.2, log=lambda s: None)
    assert f["robots"] == 2 and "workdir" not in f
    assert f["project_modules"] == []  # no mrta module in any floor process
    assert {"robots_cores", "echo_cores", "router_cores"} <= f["cpu"].keys()  # each role's CPU, measured
    assert f["rate_hz_per_robot_mean"] > 0 and f["latency_ms_p50"] > 0
