"""Neighbourhood delivery (agents/cells.py, agents/guard.py): in real time a robot's guard hears the robots on the
cells near its output point, which hold every robot that can matter to its filter until its next subscription
takes effect; it re-subscribes as it moves; a state on a cell key passes the same checks as on a state key; and a
flood on one cell's key evicts no state of another cell (it did, and does in lock-step, in the one ring).
"""

from __future__ import annotations

import math
import queue
import time

import pytest
import zenoh
from hypothesis import given, settings
from hypothesis import strategies as st
from kit import FakeSample, FakeSession, ManualClock

from mrta.agents.cells import CELL, cell_of, cells_within
from mrta.agents.guard import HOP, PDOT_CAP, RING, SETUP, RobotGuard
from mrta.config import load_scenario
from mrta.sim.kinds import ROBOT_KINDS
from mrta.wire import Keys, RobotState, encode
from mrta.wire.session import zenoh_config

TEAM = load_scenario("team64")
GUARDS = {rid: RobotGuard(rid, TEAM, realtime=True) for rid in ("r1", "r2")}
KEYS = Keys("default")
HANG_GUARD = 30.0  # s a zenoh test waits for a delivery before it fails: a hang guard, never a speed bound

coord = st.floats(-2.0, 2.0, allow_nan=False)


@settings(max_examples=400, deadline=None)
@given(coord, coord, st.floats(0.0, 1.0), coord, coord, st.booleans())
def test_the_cells_within_a_radius_hold_every_point_within_it_and_only_cells_that_meet_the_disc(
    cx, cy, r, qx, qy, boxed
):
    box = (-1.0, 0.9, -0.5, 0.6) if boxed else None
    cells = cells_within((cx, cy), r, box=box)
    inside = box is None or (box[0] <= qx <= box[1] and box[2] <= qy <= box[3])
    if math.hypot(qx - cx, qy - cy) <= r and inside:
        assert cell_of((qx, qy)) in cells
    for i, j in cells:  # the square's nearest point to the centre is within the radius (and it meets the box)
        nx, ny = min(max(cx, i * CELL), (i + 1) * CELL), min(max(cy, j * CELL), (j + 1) * CELL)
        assert math.hypot(nx - cx, ny - cy) <= r + 1e-6
        if box is not None:
            assert box[0] < (i + 1) * CELL and i * CELL <= box[1] and box[2] < (j + 1) * CELL and j * CELL <= box[3]


@pytest.mark.parametrize("rid", ["r1", "r2"])  # a unicycle, a quadcopter
@settings(max_examples=300, deadline=None)
@given(
    cx=st.floats(-1.8, 1.8),
    cy=st.floats(-1.2, 1.2),
    a=st.floats(0, 2 * math.pi),
    s=st.floats(0, 1),
    b=st.floats(0, 2 * math.pi),
    t=st.floats(0, 1),
    kind=st.sampled_from(sorted(ROBOT_KINDS)),
    heading=st.floats(-math.pi, math.pi),
)
def test_the_guards_cells_hold_every_robot_that_can_matter_until_its_next_subscription_takes_effect(
    rid, cx, cy, a, s, b, t, kind, heading
):
    g = GUARDS[rid]
    fastest = max(g.speed.values())
    # before its next subscription takes effect the robot's point is at most HOP (then it re-subscribes) plus
    # SETUP of its own motion from the centre; a robot matters if its newest state is within the row radius,
    # or its state before that one was (at 30 Hz within SETUP, at a believed speed up to PDOT_CAP x the top)
    reach = HOP + SETUP * g.speed[g.model.kind]
    p = (cx + s * reach * math.cos(a), cy + s * reach * math.sin(a))
    matters = g.row_radius + SETUP * PDOT_CAP * fastest
    q = (p[0] + t * matters * math.cos(b), p[1] + t * matters * math.sin(b))  # its output point
    m = ROBOT_KINDS[kind]()
    off = m.point(m.pose_state(0.0, 0.0, heading))
    if g.tracks.bounds.outside((q[0] - off[0], q[1] - off[1])):
        return  # a state there is dropped (outside the arena): nobody to hear
    assert cell_of(q) in cells_within((cx, cy), g.near_radius, box=g.near_box)
    assert g.near_radius < 0.8  # ~35 of the arena's 104 cells: a third of a 64-robot team, not all of it


def _pose(kind, px, py):
    """A state of `kind` whose output point is (px, py), facing +x."""
    m = ROBOT_KINDS[kind]()
    x0 = m.pose_state(0.0, 0.0, 0.0)
    off = m.point(x0)
    return m.pose_state(px - off[0], py - off[1], 0.0)


def _declared(log):
    return {k for what, k in log if what == "declare"}


def test_the_guard_re_subscribes_after_a_hop_and_keeps_the_cells_it_left_for_the_setup_time():
    clock, session = ManualClock(), FakeSession()
    g = RobotGuard("r1", TEAM, realtime=True, clock=clock)
    g.subscribe(session, KEYS)
    assert session.log == []  # nothing before its first state: it does not know where it is
    x0 = _pose("unicycle", 0.02, 0.10)
    g.put_near(x0, b"s0")
    first = cells_within((0.02, 0.10), g.near_radius, box=g.near_box)
    assert _declared(session.log) == {KEYS.near_cell(c) for c in first}
    assert session.puts == [(KEYS.near("r1", (0, 0)), b"s0")]

    session.log.clear()
    clock.t += 0.2
    g.put_near(_pose("unicycle", 0.02 + 0.9 * HOP, 0.10), b"s1")  # within HOP of the centre: nothing changes
    assert session.log == [] and g.resubscribed == 1 and session.puts[-1] == (KEYS.near("r1", (0, 0)), b"s1")

    clock.t += 0.2
    x2 = (0.02 + 1.5 * HOP, 0.10)
    g.put_near(_pose("unicycle", *x2), b"s2")  # beyond HOP: the new cells at once, the old ones kept for now
    second = cells_within(x2, g.near_radius, box=g.near_box)
    assert second - first and first - second
    assert _declared(session.log) == {KEYS.near_cell(c) for c in second - first}
    assert not [e for e in session.log if e[0] == "undeclare"] and g.resubscribed == 2
    assert session.puts[-1] == (KEYS.near("r1", (0, 0)), b"s2") and set(g._cells) == second

    session.log.clear()
    clock.t += 0.5 * SETUP
    g.put_near(_pose("unicycle", x2[0] + 0.5 * HOP, 0.10), b"s3")
    assert session.log == []  # the cells left are still subscribed: the new ones may not be routed yet
    clock.t += 0.5 * SETUP
    g.put_near(_pose("unicycle", x2[0] + 0.6 * HOP, 0.10), b"s4")
    assert sorted(session.log) == sorted(("undeclare", KEYS.near_cell(c)) for c in first - second)

    session.log.clear()  # into the next cell (x 0.25 m and on): its copy goes to that cell's key
    x5 = (0.30, 0.10)
    g.put_near(_pose("unicycle", *x5), b"s5")
    assert ("unpublish", KEYS.near("r1", (0, 0))) in session.log and ("publish", KEYS.near("r1", (1, 0))) in session.log
    assert session.puts[-1] == (KEYS.near("r1", (1, 0)), b"s5") and set(g._cells) == cells_within(
        x5, g.near_radius, box=g.near_box
    )


def test_a_lockstep_guard_hears_every_state_key_and_puts_no_copy():
    session = FakeSession()
    g = RobotGuard("r1", TEAM, realtime=False)
    g.subscribe(session, KEYS)
    g.put_near(_pose("unicycle", 0.1, 0.1), b"s")
    assert session.log == [("declare", KEYS.all_states)] and session.puts == []


def _state(rid, seq, px, py, t=0.0):
    kind = {r.id: r.kind for r in TEAM.robots}[rid]
    x = _pose(kind, px, py)
    return RobotState(rid, -1, seq, t, kind, x, (0.0,) * len(x), (0.0, 0.0))


def test_a_state_on_a_cell_key_passes_the_state_keys_checks_and_must_lie_in_its_cell():
    clock, session = ManualClock(), FakeSession()
    g = RobotGuard("r1", TEAM, realtime=True, clock=clock)
    g.subscribe(session, KEYS)
    g.put_near(_pose("unicycle", 0.1, 0.1), b"own")
    ring = session.subs[KEYS.near_cell((0, 0))]
    ring.items += [
        FakeSample(KEYS.near("r1", (0, 0)), b"own"),  # its own copy: skipped, not decoded
        FakeSample(KEYS.near("r2", (0, 0)), encode(_state("r2", 1, 0.2, 0.1))),  # good
        FakeSample(KEYS.near("r3", (0, 0)), encode(_state("r4", 1, 0.2, 0.2))),  # r4's state on r3's key
        FakeSample(KEYS.near("r5", (0, 0)), encode(_state("r5", 1, 0.6, 0.1))),  # its point is in cell (2, 0)
    ]
    session.subs[KEYS.near_cell((-1, 0))].items.append(
        FakeSample(KEYS.near("r6", (-1, 0)), encode(_state("r6", 1, -0.1, 0.1)))
    )  # good, another cell
    g.poll()
    assert set(g.others) == {"r2", "r6"} and g.received == 5 and g.decoded == 4
    assert g.drops.snapshot() == {("state", "spoofed"): 1, ("state", "bad_key"): 1}


def _wait(q, want, timeout=HANG_GUARD):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        try:
            if q.get(timeout=0.2) == want:
                return
        except queue.Empty:
            pass
    pytest.fail(f"{want!r} not delivered within {timeout} s")


@pytest.mark.parametrize("realtime", [True, False])
def test_a_flood_on_one_robots_key_evicts_no_state_of_a_robot_on_another_cell(router, realtime):
    """r3 floods its key with 10 x RING states after r2's one state: in real time r2's cell ring still holds it;
    in lock-step (one ring of RING over every state key, as every guard had) the flood evicts it."""
    ep, _ = router
    guard_session = zenoh.open(zenoh_config("client", [ep]))
    team = zenoh.open(zenoh_config("client", [ep]))
    try:
        g = RobotGuard("r1", TEAM, realtime=realtime)
        g.subscribe(guard_session, KEYS)
        g.put_near(_pose("unicycle", 0.1, 0.1), encode(_state("r1", 1, 0.1, 0.1)))
        r2, r3 = (0.6, 0.1), (0.1, 0.4)  # in cells (2, 0) and (0, 1), both near r1
        key2 = KEYS.near("r2", cell_of(r2)) if realtime else KEYS.state("r2")
        key3 = KEYS.near("r3", cell_of(r3)) if realtime else KEYS.state("r3")
        seen = queue.Queue()  # an observer in the guard's session: what has reached its rings
        for key in (key2, key3):
            guard_session.declare_subscriber(key, lambda s: seen.put(s.payload.to_bytes()))
        block = {"congestion_control": zenoh.CongestionControl.BLOCK}

        def deliver(key, payload):  # resent until the routes carry it
            deadline = time.monotonic() + HANG_GUARD
            while True:
                team.put(key, payload, **block)
                try:
                    if seen.get(timeout=0.2) == payload:
                        return
                except queue.Empty:
                    assert time.monotonic() < deadline, f"no route to {key}"

        deliver(key3, encode(_state("r3", 1, *r3)))
        deliver(key2, encode(_state("r2", 1, *r2)))
        g.poll()  # the resends, taken in; then one fresh state of r2
        mark = encode(_state("r2", 2, *r2))
        team.put(key2, mark, **block)
        _wait(seen, mark)
        for seq in range(10 * RING):
            team.put(key3, encode(_state("r3", 1000 + seq, *r3)), **block)
        last = encode(_state("r3", 9999, *r3))
        team.put(key3, last, **block)
        _wait(seen, last)  # the link is FIFO and one thread fills the rings: every flood sample is in
        g.others.pop("r2")
        g.poll()
        assert ("r2" in g.others) == realtime
        assert "r3" in g.others
    finally:
        team.close()
        guard_session.close()
