"""The robot's guard takes in the other robots' states: only the newest per key, and in real time not those of
robots that cannot be within the filter's pair radius; its answers are those of decoding every state, bit for bit.

A 32-robot team moves by its true dynamics under random commands at full speed (sim bodies, one injected
clock, a state from every robot every period into a fake ring); robot 0's guard filters hostile and ordinary
commands. A second guard on the same states decodes every one of them.
"""
from __future__ import annotations

import random

from agents.body import SimBody
from agents.guard import RobotGuard
from mrta.config import load_scenario
from mrta.wire import Keys, RobotState, encode


class Ring:
    """The zenoh ring channel's try_recv over a list."""

    def __init__(self):
        self.items = []

    def try_recv(self):
        return self.items.pop(0) if self.items else None


class Sample:
    kind = "PUT"

    def __init__(self, key, payload):
        self.key_expr, self.payload = key, payload


class Clock:
    t = 100.0

    def __call__(self):
        return self.t


def _guard(rid, sc, clock, keys):
    g = RobotGuard(rid, sc, realtime=True, clock=clock)
    g._sub, g._own_key = Ring(), keys.state(rid)
    g._robot_of = {keys.state(r): r for r in g.kinds}
    return g


def test_skipping_states_out_of_reach_changes_no_answer():
    sc = load_scenario("team32")
    keys, clock, rng = Keys("default"), Clock(), random.Random(7)
    bodies = [SimBody.from_scenario(sc, rid) for rid in sc.robot_ids]
    me = sc.robot_ids[0]
    lean, full = _guard(me, sc, clock, keys), _guard(me, sc, clock, keys)
    full.realtime = False  # the reference: every newest state decoded
    seq = {rid: 1000 for rid in sc.robot_ids}
    last = {rid: b.apply((0.0, 0.0), sc.dt) for rid, b in zip(sc.robot_ids, bodies)}
    for k in range(300):
        clock.t += sc.dt
        for rid, b in zip(sc.robot_ids[1:], bodies[1:]):
            seq[rid] += 1
            s = last[rid]
            payload = encode(RobotState(rid, -1, seq[rid], clock.t, b.kind, s.x, s.xdot, s.u))
            for g in (lean, full):
                g._sub.items.append(Sample(keys.state(rid), payload))
            lim = b.model.input_limits
            last[rid] = b.apply((rng.choice((-1, 1)) * lim[0], rng.uniform(-1, 1) * lim[1]), sc.dt)
        lim = bodies[0].model.input_limits
        u = (3 * lim[0], 0.0) if k % 3 else (rng.uniform(-1, 1) * lim[0], rng.uniform(-1, 1) * lim[1])
        x = bodies[0].state()
        got, ref = lean(u, x), full(u, x)
        assert got == ref, (k, got, ref)
        bodies[0].apply(got, sc.dt)
    assert lean.corrected == full.corrected > 100  # the filter really worked on what it heard
    assert lean.skipped > 0.3 * 300 * 31 and full.skipped == 0  # and most far states were never decoded
    assert lean.decoded + lean.skipped == full.decoded == 300 * 31


def test_only_the_newest_state_per_key_is_decoded_and_only_when_filtering():
    sc = load_scenario("team4")
    keys, clock = Keys("default"), Clock()
    g = _guard(sc.robot_ids[0], sc, clock, keys)
    other = sc.robots[1]
    from sim.kinds import ROBOT_KINDS

    x = ROBOT_KINDS[other.kind].pose_state(other.x, other.y, other.theta)
    for seq in range(1, 11):  # ten states of one robot queued between two polls
        g._sub.items.append(Sample(keys.state(other.id), encode(
            RobotState(other.id, -1, seq, 0.0, other.kind, x, (0.0,) * len(x), (0.0, 0.0)))))
    g.drain()  # a period without a command: emptied, nothing decoded
    assert g.decoded == 0 and not g._sub.items
    g.poll()
    assert g.decoded == 1 and g.others[other.id][0].seq == 10
