"""The robot's guard takes in the other robots' states: only the newest per key, and in real time not those of
robots that cannot be within the filter's row radius; its answers are those of decoding every state, bit for bit.

A 32-robot team moves by its true dynamics under random commands at full speed (sim bodies, one injected
clock, a state from every robot every period into a fake ring); robot 0's guard filters hostile and ordinary
commands. A second guard on the same states decodes every one of them.
"""

from __future__ import annotations

import math
import random

from kit import FakeSample, ManualClock

from mrta.agents.body import SimBody
from mrta.agents.guard import PAIR_RADIUS, PDOT_CAP, RobotGuard
from mrta.config import load_scenario
from mrta.wire import Keys, RobotState, encode


class Ring:
    """The zenoh ring channel's try_recv over a list."""

    def __init__(self):
        self.items = []

    def try_recv(self):
        return self.items.pop(0) if self.items else None


def _guard(rid, sc, clock, keys):
    g = RobotGuard(rid, sc, realtime=True, clock=clock)
    g._sub, g._own_key = Ring(), keys.state(rid)
    g._robot_of = {keys.state(r): r for r in g.kinds}
    return g


def test_skipping_states_out_of_reach_changes_no_answer():
    sc = load_scenario("team32")
    keys, clock, rng = Keys("default"), ManualClock(), random.Random(7)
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
                g._sub.items.append(FakeSample(keys.state(rid), payload))
            lim = b.model.input_limits
            last[rid] = b.apply((rng.choice((-1, 1)) * lim[0], rng.uniform(-1, 1) * lim[1]), sc.dt)
        lim = bodies[0].model.input_limits
        u = (3 * lim[0], 0.0) if k % 3 else (rng.uniform(-1, 1) * lim[0], rng.uniform(-1, 1) * lim[1])
        x = bodies[0].state()
        got, ref = lean(u, x), full(u, x)
        boxed = tuple(min(max(v, -m), m) for v, m in zip(u, lim))  # what the guard filters: u clipped to the box
        every = full.filter(full.model, x, boxed, full.neighbours(clock.t))[0]  # every robot heard passed to it
        assert got == ref == every, (k, got, ref, every)
        bodies[0].apply(got, sc.dt)
    assert lean.corrected == full.corrected > 100  # the filter really worked on what it heard
    assert lean.skipped > 0.3 * 300 * 31 and full.skipped == 0  # and most far states were never decoded
    assert lean.decoded + lean.skipped == full.decoded == 300 * 31


def test_only_the_newest_state_per_key_is_decoded_and_only_when_filtering():
    sc = load_scenario("team4")
    keys, clock = Keys("default"), ManualClock()
    g = _guard(sc.robot_ids[0], sc, clock, keys)
    other = sc.robots[1]
    from mrta.sim.kinds import ROBOT_KINDS

    x = ROBOT_KINDS[other.kind].pose_state(other.x, other.y, other.theta)
    for seq in range(1, 11):  # ten states of one robot queued between two polls
        g._sub.items.append(
            FakeSample(
                keys.state(other.id),
                encode(RobotState(other.id, -1, seq, 0.0, other.kind, x, (0.0,) * len(x), (0.0, 0.0))),
            )
        )
    g.drain()  # a period without a command: emptied, nothing decoded
    assert g.decoded == 0 and not g._sub.items
    g.poll()
    assert g.decoded == 1 and g.others[other.id][0].seq == 10


def _pair_case(rng, g, d, kinds):
    """An own state and command, a few near robots, and one more robot at output-point distance d whose
    velocity is at the cap pointing anywhere (towards this robot among them)."""
    from mrta.sim.kinds import ROBOT_KINDS

    m = g.model
    lim = m.input_limits
    x = m.pose_state(rng.uniform(-1.4, 1.4), rng.uniform(-0.8, 0.8), rng.uniform(-3.1, 3.1))
    u = tuple(rng.uniform(-3, 3) * lim[k] for k in (0, 1))
    px, py = m.point(x)
    near = []
    for _ in range(rng.randrange(3)):
        mj = ROBOT_KINDS[rng.choice(kinds)]()
        a, r = rng.uniform(-3.2, 3.2), rng.uniform(0.18, 0.45)
        xj = mj.pose_state(px + r * math.cos(a), py + r * math.sin(a), rng.uniform(-3.1, 3.1))
        v = [(rng.uniform(-0.3, 0.3), rng.uniform(-0.3, 0.3)) for _ in range(2)]
        near.append((mj, xj, *v))  # its measured output-point and centre velocities
    mf = ROBOT_KINDS[rng.choice(kinds)]()
    a = rng.uniform(-3.2, 3.2)
    th = rng.uniform(-3.1, 3.1)
    q0 = mf.point(mf.pose_state(0.0, 0.0, th))  # the point's offset from the pose
    xf = mf.pose_state(px + d * math.cos(a) - q0[0], py + d * math.sin(a) - q0[1], th)
    cap, cap_c = PDOT_CAP * g.speed[mf.kind], PDOT_CAP * g.cspeed[mf.kind]
    toward = a + math.pi + (rng.uniform(-0.3, 0.3) if rng.random() < 0.7 else rng.uniform(-3.1, 3.1))
    far = (
        mf,
        xf,
        (cap * math.cos(toward), cap * math.sin(toward)),
        (cap_c * math.cos(toward), cap_c * math.sin(toward)),
    )
    return x, u, near, far


# How much closer than the row radius some answer must change: the body rows' bound takes the centres as close as
# the output points' offsets allow (0.1 m for two unicycles), which few states reach.
CLOSER = 0.08


def test_beyond_the_row_radius_a_pair_changes_no_answer_and_within_it_it_does():
    """What the skipping relies on: a robot at least row_radius away (output points), whatever its state and its
    velocity up to the cap, changes none of the filter's answers (the command itself when it passes, the
    correction and status otherwise); CLOSER it does change some. The radius is about half the pair radius."""
    sc = load_scenario("team64")
    rng = random.Random(11)
    kinds = sorted({r.kind for r in sc.robots})
    for rid in sc.robot_ids[:2]:  # a unicycle and a quadcopter
        g = RobotGuard(rid, sc, realtime=True)
        assert 0.3 < g.row_radius < 0.6 * PAIR_RADIUS
        changed = 0
        for _ in range(4000):
            x, u, near, far = _pair_case(rng, g, rng.uniform(g.row_radius, PAIR_RADIUS), kinds)
            (a, ia), (b, ib) = g.filter(g.model, x, u, near), g.filter(g.model, x, u, near + [far])
            assert a == b and (ia["corrected"], ia["status"]) == (ib["corrected"], ib["status"]), (x, u, far)
            assert (a is u) == (b is u)
            x, u, near, far = _pair_case(rng, g, g.row_radius - CLOSER, kinds)
            changed += g.filter(g.model, x, u, near)[0] != g.filter(g.model, x, u, near + [far])[0]
        assert changed > 0


def test_a_neighbours_velocity_is_believed_up_to_the_cap():
    sc = load_scenario("team4")
    clock = ManualClock()
    g = RobotGuard(sc.robot_ids[0], sc, realtime=True, clock=clock)
    other = sc.robots[1]
    from mrta.sim.kinds import ROBOT_KINDS

    m = ROBOT_KINDS[other.kind]()
    x = m.pose_state(other.x, other.y, other.theta)
    fast = (30.0, -40.0) + (0.0,) * (len(x) - 2)
    slow = (0.03, -0.04) + (0.0,) * (len(x) - 2)
    for seq, xdot in ((1, slow), (2, fast)):
        assert g.offer(RobotState(other.id, -1, seq, 0.0, other.kind, x, xdot, (0.0, 0.0)), clock.t)
        ((_, _, v, vc),) = g.neighbours(clock.t)
        if xdot is slow:
            assert v == m.point_velocity(x, slow) and vc == m.centre_velocity(x, slow)
        else:
            cap, cap_c = PDOT_CAP * g.speed[other.kind], PDOT_CAP * g.cspeed[other.kind]
            assert math.isclose(math.hypot(*v), cap) and math.isclose(v[0] / v[1], 30.0 / -40.0)
            assert math.isclose(math.hypot(*vc), cap_c) and math.isclose(vc[0] / vc[1], 30.0 / -40.0)


def test_a_command_beyond_the_robots_limits_is_clipped_and_counted_before_the_filter():
    """A compromised or buggy allocator's u = (1e200, 0) (it raised OverflowError in the filter and ended every
    agent): the guard clips it to the robot's limits, counts it, and the filter answers a safe input."""
    sc = load_scenario("exp1")
    rid = sc.robot_ids[0]
    guard = RobotGuard(rid, sc, realtime=True, clock=ManualClock())
    x = sc.initial_states()[0].tolist()
    lim = guard.model.input_limits
    for u in [(1e200, 0.0), (-1e308, 1e308), (0.5 * lim[0], 10 * lim[1])]:
        out = guard(u, x)
        assert all(math.isfinite(v) and abs(v) <= m for v, m in zip(out, lim))
    assert guard.stats()["clipped"] == 3
    inside = (0.5 * lim[0], 0.0)
    assert guard(inside, x) == inside and guard.stats()["clipped"] == 3  # within the limits: untouched
