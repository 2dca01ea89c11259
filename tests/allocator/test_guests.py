"""Robots beyond the scenario list (docs/missions.md sec. 4) and robots a remove_robot event takes out, at the
allocator: its inbox fed by hand and its real-time step run on an injected clock (no zenoh, no timing luck).

- an open team admits a robot it does not list on its robot_info (its token may come first) and commands it from
  the next step; a closed team refuses it, counted under unknown_robot on every key it uses;
- every admission is bounded: a flood of new ids gets JOIN_BURST through at once and MAX_GUESTS in all, the rest
  counted over_budget before decoding; an implausible or spoofed announcement admits nobody; the scenario's robots
  are commanded throughout;
- real time: a removed robot's every new state is answered by one command with `leave` (u = 0), never allocated.
"""

from __future__ import annotations

import threading
from dataclasses import replace

import msgpack
from kit import DELETE, PUT, FakeSample, FakeSession, ManualClock

from mrta.allocator.node.node import AllocatorNode
from mrta.allocator.node.realtime import RealtimeLoop
from mrta.config import load_scenario
from mrta.config.guests import JOIN_BURST, JOIN_RATE, MAX_GUESTS
from mrta.sim.kinds import model_params
from mrta.sim.robots import SingleIntegrator
from mrta.wire import Allocation, Command, Keys, RobotInfo, RobotState, decode, encode

SC = load_scenario("exp1")
KEYS = Keys("default")
DT = SC.dt


def _node(scenario, clock):
    node = AllocatorNode(FakeSession(), scenario, "baseline", 0, "default", True, 10_000, threading.Event())
    node.inbox.clock = clock
    return node


def _alive(rid, instance="a" * 16, gone=False):
    return FakeSample(f"mrta/default/alive/agent/{rid}/{instance}", kind=DELETE if gone else PUT)


def _info(rid, key_id=None, **limits):
    """rid's robot_info (on key_id's key); `limits` replace values in the payload (the encoder would refuse them)."""
    params = model_params(SingleIntegrator())
    body = msgpack.unpackb(encode(RobotInfo(rid, "single_integrator", tuple(params), tuple(params.values()))))
    body["values"] = [limits.get(n, v) for n, v in zip(body["params"], body["values"])]
    return FakeSample(KEYS.info(key_id or rid), msgpack.packb(body))


def _state(rid, seq, t, kind="unicycle", x=None):
    if x is None:
        i = SC.robot_ids.index(rid)
        x = tuple(float(v) for v in SC.initial_states()[i])
    n = len(x)
    return FakeSample(KEYS.state(rid), encode(RobotState(rid, -1, seq, t, kind, x, (0.0,) * n, (0.0, 0.0))))


def _step(node, clock) -> tuple[dict, list]:
    """One real-time step (the free schedule's): ({robot: its command}, the allocation's robots)."""
    sent = len(node.session.puts)
    loop = node.loop if hasattr(node, "loop") else RealtimeLoop(node, "free", 0.5)
    node.loop = loop
    with node.inbox.cond:
        newest = loop._usable_states(clock())
        chosen = loop._gather(newest, clock())
    loop._realtime_step(clock(), chosen, None)
    out = node.session.puts[sent:]
    cmds = {c.robot: c for c in (decode(p, Command) for k, p in out if k.endswith("/cmd"))}
    allocs = [decode(p, Allocation) for k, p in out if k == KEYS.allocation]
    return cmds, list(allocs[-1].robots) if allocs else []


def _team_states(node, clock, seq):
    for rid in SC.robot_ids:
        seq[rid] = seq.get(rid, 100) + 1
        node.inbox.on_state(_state(rid, seq[rid], clock.t))


def _join(node, clock, rid="r9", x=(0.0, 0.5)):
    ib = node.inbox
    ib.on_agent_alive(_alive(rid))  # its token before its announcement
    ib.on_info(_info(rid))
    ib.on_state(_state(rid, 7, clock.t, "single_integrator", x))


def test_an_open_team_admits_a_robot_beyond_its_list_and_commands_it_from_the_next_step():
    clock = ManualClock(1000.0)
    node = _node(replace(SC, open=True), clock)
    for rid in SC.robot_ids:
        node.inbox.on_agent_alive(_alive(rid))
    seq: dict = {}
    _team_states(node, clock, seq)
    cmds, robots = _step(node, clock)
    assert set(cmds) == set(robots) == set(SC.robot_ids)
    _join(node, clock)
    clock.t += DT
    _team_states(node, clock, seq)
    cmds, robots = _step(node, clock)
    assert "r9" in robots and cmds["r9"].answers == 7 and set(cmds) == set(SC.robot_ids) | {"r9"}
    assert node.inbox.models["r9"] == SingleIntegrator() and node.inbox.guests.admitted == {"r9": "single_integrator"}
    node.inbox.on_agent_alive(_alive("r9", gone=True))  # it goes: out of the allocation from the next step
    clock.t += DT
    _team_states(node, clock, seq)
    cmds, robots = _step(node, clock)
    assert "r9" not in robots and "r9" not in cmds and set(cmds) == set(SC.robot_ids)
    result = node.result()
    assert result.events["guests"] == {"r9": "single_integrator"} and "r9" in result.scenario.robot_ids


def test_a_closed_team_refuses_it_counted_on_every_key():
    clock = ManualClock(1000.0)
    node = _node(SC, clock)
    for rid in SC.robot_ids:
        node.inbox.on_agent_alive(_alive(rid))
    seq: dict = {}
    _join(node, clock)
    _team_states(node, clock, seq)
    cmds, robots = _step(node, clock)
    assert "r9" not in robots and set(cmds) == set(SC.robot_ids)
    got = node.drops.snapshot()
    assert {got[(t, "unknown_robot")] for t in ("alive", "info", "state")} == {1}, got


def test_admissions_are_bounded_and_a_bad_announcement_admits_nobody():
    clock = ManualClock(1000.0)
    node = _node(replace(SC, open=True), clock)
    ib = node.inbox
    ib.on_info(_info("r8", speed_max=100.0))  # beyond the kind's plausible range
    ib.on_info(_info("r8", key_id="r7"))  # r8's announcement on r7's key
    assert ib.guests.admitted == {} and "r8" not in ib.kind and "r7" not in ib.kind
    snap = node.drops.snapshot()
    assert snap[("info", "out_of_range")] == 1 and snap[("info", "spoofed")] == 1
    for i in range(200):  # a flood of new ids at one instant
        ib.on_info(_info(f"g{i}"))
    assert len(ib.guests.admitted) == int(JOIN_BURST) - 2  # the two bad ones spent their share (before decoding)
    t_full = (MAX_GUESTS - JOIN_BURST) / JOIN_RATE
    for k in range(int(2 * t_full / 0.1)):  # 10 new ids a second beyond the rate, for twice as long as it takes
        clock.t += 0.1
        ib.on_info(_info(f"h{k}"))
    assert len(ib.guests.admitted) == MAX_GUESTS and len(ib.order) == len(SC.robots) + MAX_GUESTS
    assert node.drops.snapshot()[("info", "over_budget")] == 200 + int(2 * t_full / 0.1) - MAX_GUESTS
    for i in range(10 * MAX_GUESTS):  # tokens of ids never admitted: a bounded number kept
        ib.on_agent_alive(_alive(f"z{i}"))
    assert len(ib.guests.pending) <= 2 * MAX_GUESTS
    for rid in SC.robot_ids:
        ib.on_agent_alive(_alive(rid))
    cmds, _ = _step_after_states(node, clock)
    assert set(SC.robot_ids) <= set(cmds)  # the scenario's robots commanded all along


def _step_after_states(node, clock):
    seq: dict = {}
    _team_states(node, clock, seq)
    return _step(node, clock)


def test_a_removed_robot_is_answered_with_leave_once_per_state_in_real_time():
    clock = ManualClock(1000.0)
    sc = load_scenario("mission")  # r4 removed at 60 s: the first step on this clock is past it
    node = _node(sc, clock)
    for rid in sc.robot_ids:
        node.inbox.on_agent_alive(_alive(rid))
    seq: dict = {}
    _team_states(node, clock, seq)
    cmds, robots = _step(node, clock)
    assert "r4" not in robots and cmds["r4"].leave is True and cmds["r4"].u == (0.0, 0.0)
    assert cmds["r4"].answers == seq["r4"] and all(cmds[r].leave is None for r in robots)
    clock.t += DT
    cmds, robots = _step(node, clock)  # no new state from r4: nothing more to it
    assert "r4" not in cmds
    _team_states(node, clock, seq)
    cmds, robots = _step(node, clock)
    assert cmds["r4"].leave is True and cmds["r4"].answers == seq["r4"] and "r4" not in robots
