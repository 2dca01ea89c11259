"""The allocator's Psi fallback (last Psi, then nominal) and its team's membership from liveliness tokens."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
from kit import FakeSample

from mrta.allocator.node import PsiPolicy, TeamInbox
from mrta.config import load_scenario
from mrta.wire import DropCounter, Keys, RobotState, encode


def test_psi_policy_falls_back_to_the_last_psi_then_nominal_and_counts():
    p = PsiPolicy(robust=True, max_age=0.1, dt=0.033, lockstep=True)
    a, b = np.full((8, 3), 0.01), np.full((8, 3), 0.02)
    assert p.choose(0, 0.0, ["r1", "r2"], {"r1": a}) == [a, None]  # r2: no Psi yet: nominal
    out = p.choose(1, 0.0, ["r1", "r2"], {"r2": b})
    assert out[0] is a and out[1] is b  # r1: last Psi, 1 step old
    assert p.choose(3, 0.0, ["r1"], {})[0] is a  # 3 steps = 0.099 s <= 0.1 s
    assert p.choose(4, 0.0, ["r1"], {}) == [None]  # 0.132 s: nominal
    assert p.counts == {"psi_last_used": 2, "psi_nominal": 2}
    assert p.choose(5, 0.0, ["r1"], {"r1": b})[0] is b and p.mode["r1"] == "fresh"
    assert PsiPolicy(robust=False, max_age=1.0, dt=0.033, lockstep=True).choose(0, 0.0, ["r1"], {"r1": a}) is None
    rt = PsiPolicy(robust=True, max_age=0.5, dt=0.033, lockstep=False)
    rt.choose(0, 10.0, ["r1"], {"r1": a})
    assert rt.choose(9, 10.4, ["r1"], {})[0] is a and rt.choose(10, 10.6, ["r1"], {}) == [None]


def test_team_inbox_membership_from_liveliness():
    sc = load_scenario("exp2")
    keys, drops = Keys(), DropCounter()
    ib = TeamInbox(sc, drops)
    g1, q1 = sc.robot_ids[0], sc.robot_ids[1]
    st = RobotState(q1, 0, 0, 0.0, "single_integrator", [0.0, 0.0], [0.0, 0.0], [0.0, 0.0])
    ib.on_state(FakeSample(keys.state(q1), encode(st)))  # before its token: kept, not usable yet
    ib.on_agent_alive(FakeSample(keys.alive("agent", q1, "i1")))
    ib.on_agent_alive(FakeSample(keys.alive("agent", g1, "i1")))
    ib.on_agent_alive(FakeSample(keys.alive("agent", "stranger", "i1")))
    assert ib.member_ids() == [g1, q1]  # scenario order, not join order; strangers ignored
    with ib.cond:
        assert ib.state_since_join(q1) is None
    st = replace(st, seq=1)  # its next state
    ib.on_state(FakeSample(keys.state(q1), encode(st)))
    with ib.cond:
        assert ib.state_since_join(q1)[0] == st
    ib.on_state(FakeSample(keys.state(q1), encode(replace(st, kind="unicycle", x=(0, 0, 0), xdot=(0, 0, 0)))))
    ib.on_state(FakeSample(keys.state(g1), encode(st)))  # q1's state on g1's key
    ib.on_state(FakeSample(keys.state(q1), b"\x93\x01"))
    with ib.cond:
        ib.take_in()  # queued by the callbacks, decoded when the loop looks
    assert drops.count("state", "out_of_range") == 1 and drops.count("state", "spoofed") == 1
    assert drops.count("state") == 3
    ib.on_agent_alive(FakeSample(keys.alive("agent", q1, "i1"), kind="SampleKind.DELETE"))
    assert ib.member_ids() == [g1] and q1 not in ib.states and (ib.joined, ib.left) == (2, 1)
