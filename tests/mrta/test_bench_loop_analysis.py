"""`mrta bench loop`'s arithmetic on synthetic records: pairing, targets, the secured comparison, exit stats."""

from __future__ import annotations

import json
import math

import pytest

from mrta.bench.loop import (
    analyse,
    format_parts,
    format_secure,
    format_table,
    held,
    scale_targets,
    secure_targets,
    targets,
)


def _synthetic(dt=0.033, n_steps=40, phase=(0.010, 0.020), react=0.004, trip=0.0002):
    """Two robots put a state every dt at fixed phases; the allocator steps at k*dt; commands arrive `react` later."""
    t0 = 100.0
    agents = {
        rid: {"pub": [(j, t0 + ph + (j - 1) * dt) for j in range(n_steps + 2)], "rx": []}
        for rid, ph in zip(("r1", "r2"), phase)
    }
    steps, seq = [], 0
    for k in range(n_steps):
        start = t0 + k * dt
        used = []
        for ph in phase:
            j = int(math.floor((start - (t0 + ph)) / dt + 1e-9)) + 1  # the newest state put before the start
            t_pub = t0 + ph + (j - 1) * dt
            used.append((j, t_pub - 50.0, t_pub + trip))  # (period counter, the agent's own t, allocator receipt)
        for rid in ("r1", "r2"):
            agents[rid]["rx"].append((seq, start + react))
            seq += 1
        steps.append(
            {
                "k": k,
                "t": k * dt,
                "t_in": start,
                "t_out": start + react / 2,
                "seq0": seq - 2,
                "seq1": seq,
                "ids": ["r1", "r2"],
                "used": used,
                "miqp": 0.002,
                "t_solved": start + react / 8,
                "t_sent": start + react / 4,
                "timing": {"miqp": 0.0002, "rows_and_update": 0.0001, "safety_filter": 0.0003},
            }
        )
    return {"t0": t0, "t_end": t0 + n_steps * dt, "dt": dt, "steps": steps, "events": {"overruns": 0}}, agents


def test_analyse_pairs_each_command_with_the_state_its_step_used():
    dt, react = 0.033, 0.004
    hook, agents = _synthetic(dt=dt, react=react)
    f = analyse(hook, agents, warmup=0.2)
    assert f["robots_measured"] == 2 and f["commands_lost"] == 0 and f["commands_unmatched"] == 0
    assert f["pairs"] == f["commands"] == 2 * f["steps"]
    # robots put their states 10 and 20 ms after the allocator's tick: ages dt - 10 = 23 ms and dt - 20 = 13 ms
    assert f["age_ms_p50"] == pytest.approx(18.0, abs=5.1)
    assert f["age_ms_p99"] == pytest.approx(23.0, abs=0.1)
    assert f["reaction_ms_p50"] == pytest.approx(react * 1e3, abs=1e-6)
    assert f["latency_ms_p99"] == pytest.approx(23.0 + react * 1e3, abs=0.1)
    assert f["state_to_allocator_ms_p50"] == pytest.approx(0.2, abs=1e-6)
    assert f["period_ms_p50"] == pytest.approx(dt * 1e3) and f["rate_hz_per_robot_mean"] == pytest.approx(1 / dt)
    assert held(f)
    # a command that never arrived is counted as lost, not paired
    agents["r2"]["rx"] = agents["r2"]["rx"][:-3]
    f2 = analyse(hook, agents, warmup=0.2)
    assert f2["commands_lost"] == 3 and f2["pairs"] == f["pairs"] - 3
    assert f2["rate_hz_per_robot_min"] < f["rate_hz_per_robot_min"]
    # a step from the state the step before used is late: counted per robot-step
    assert f["late_frac"] == 0.0
    hook["steps"][-1]["used"][0] = hook["steps"][-2]["used"][0]
    assert analyse(hook, agents, warmup=0.2)["late_frac"] == pytest.approx(1 / (2 * f["steps"]))


def test_the_latency_is_split_into_its_parts():
    dt, react, trip = 0.033, 0.004, 0.0002
    hook, agents = _synthetic(dt=dt, react=react, trip=trip)
    f = analyse(hook, agents, warmup=0.2)
    assert f["wait_ms_p50"] == pytest.approx(f["age_ms_p50"] - trip * 1e3, abs=1e-6)  # receipt -> start
    assert f["prepare_ms_p50"] == pytest.approx(0.0, abs=1e-9)  # t_in is the start here
    assert f["rows_miqp_ms_p50"] == pytest.approx(0.3) and f["filter_ms_p50"] == pytest.approx(0.3)
    assert f["send_ms_p50"] == pytest.approx(react / 8 * 1e3)
    assert f["down_ms_p50"] == pytest.approx(react * 3 / 4 * 1e3)  # last put -> arrival
    floor = {"latency_ms_p50": 3.0, "age_ms_p50": 1.5, "echo_ms_p50": 0.1, "reaction_ms_p50": 1.5}
    text = format_parts([dict(f, scenario="team2")], {"team2": floor})
    assert "team" in text and "floor" in text and "1.40" in text  # the floor's transit back: reaction - echo


def test_targets_say_not_measured_without_a_16_robot_team():
    hook, agents = _synthetic()
    f = analyse(hook, agents, warmup=0.2)
    assert "not measured" in targets([f])[0]
    f16 = dict(f, robots=16)
    lines = targets([f16])
    assert len(lines) == 2 and lines[0].endswith("MISS") and lines[1].endswith("PASS")  # ~27 ms vs 4 ms
    assert "latency p50 ms" in format_table([f])


def test_the_secured_comparison_gives_ratios_and_a_verdict_per_team():
    hook, agents = _synthetic()
    plain = analyse(hook, agents, warmup=0.2)
    slower = dict(plain, latency_ms_p50=2 * plain["latency_ms_p50"], latency_ms_p99=1.1 * plain["latency_ms_p99"])
    table = format_secure([(plain, slower)])
    cells = [c.strip() for c in table.splitlines()[-1].split("|")]
    assert cells[2] == "1.000" and cells[4] == "2.00" and cells[6] == "1.10", table
    assert secure_targets([(plain, slower)])[0].endswith("PASS")  # the rate held, p99 1.1x <= 1.25x
    assert secure_targets([(plain, dict(slower, latency_ms_p99=2 * plain["latency_ms_p99"]))])[0].endswith("MISS")
    lossy = dict(plain, rate_hz_per_robot_mean=0.9 * plain["rate_hz_per_robot_mean"])
    assert secure_targets([(plain, lossy)])[0].endswith("MISS")


def test_the_states_an_agent_heard_are_read_from_its_exit_stats():
    from types import SimpleNamespace

    from mrta.bench.loop.runner import _states_heard

    def agent(received, seconds):
        stats = {"started_at": 10.0, "ended_at": 10.0 + seconds, "states_received": received}
        return SimpleNamespace(out=["agent r1 ready\n", "stats " + json.dumps(stats) + "\n"])

    # 300 states over 10 s at 30 Hz: 1 a period; 1200: 4; 900: 3; the median is 3
    assert _states_heard([agent(300, 10.0), agent(1200, 10.0), agent(900, 10.0)], 1 / 30) == pytest.approx(3.0)
    assert _states_heard([SimpleNamespace(out=["killed before its stats"])], 1 / 30) is None


def test_scale_targets_judge_compute_the_64_robot_team_and_agent_memory():
    hook, agents = _synthetic()
    f = analyse(hook, agents, warmup=0.2)
    lines = scale_targets([dict(f, robots=16)])
    assert "step compute p99 <= 3 ms at 16 robots" in lines[0] and "not measured" in lines[1]
    assert lines[0].endswith("PASS" if f["step_compute_ms_p99"] <= 3.0 else "MISS")
    big = dict(f, robots=64, agent_rss_mb_median=25.0, agent_hwm_mb_median=29.0)
    lines = scale_targets([big])
    assert lines[1].endswith("PASS") and lines[2].endswith("PASS")  # held, nothing lost, 29 MB peak
    lines = scale_targets([dict(big, commands_lost=1, agent_hwm_mb_median=31.0)])
    assert lines[1].endswith("MISS") and lines[2].endswith("MISS")
