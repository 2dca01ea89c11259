"""agents/: the Body interface and SimBody, the agent's command inbox and loops, and one agent over zenoh.

The loops are driven directly (a fake publish, commands offered by hand), so
the lock-step rules and the watchdog are checked without timing luck; one test
runs `mrta.agents.node.process.main` in a thread against a loopback router and feeds it
malformed payloads.
"""

from __future__ import annotations

import queue
import threading
import time

import msgpack
import numpy as np
import pytest
import zenoh
from kit import FakeSample, ManualClock, wait_matched

from mrta.agents.body import Body, SimBody
from mrta.agents.node.inbox import AgentObservers, CommandInbox
from mrta.agents.node.loop import Agent
from mrta.agents.node.process import main as agent_main
from mrta.config import load_scenario
from mrta.sim.robots import SingleIntegrator, Unicycle
from mrta.sim.world import DisturbanceRegion, World
from mrta.wire import Command, DropCounter, Keys, RobotState, encode
from mrta.wire.session import loopback_endpoint, open_router, zenoh_config

# s a test waits for the agent before it fails: a hang guard (ms quiet, seconds at load 14), never a speed bound
HANG_GUARD = 30.0
pytestmark = pytest.mark.timeout(4 * HANG_GUARD)

DT = 0.033


INST = "a11ce"  # the allocator instance of these tests


def _cmd(step, u=(0.1, 0.5), seq=0, robot="r1", answers=0, instance=INST):
    return Command(robot, step, list(u), instance, seq, answers, 0.0)


# --- SimBody -------------------------------------------------------------------------------


@pytest.mark.parametrize("model,x0", [(Unicycle(), [0.1, 0.2, 3.0]), (SingleIntegrator(), [-0.5, 0.3])])
def test_simbody_moves_exactly_like_the_world(model, x0):
    """Bit for bit: state, measured xdot and applied (saturated) input, with a disturbance region."""
    regions = [DisturbanceRegion(-1.6, 0.5, -1.0, 1.0, 0.05, ("unicycle", "single_integrator"))]
    body = SimBody(model, x0, regions)
    world = World(["r"], [model], [np.array(x0, dtype=float)], regions)
    rng = np.random.default_rng(3)
    for _ in range(200):
        u = rng.uniform(-1.5, 1.5, size=2) * model.u_max  # often beyond the limits: saturated
        got = body.apply(u, DT)
        ref = world.step(u[None, :], DT)
        assert np.array_equal(got.x, ref.states[0])
        assert np.array_equal(got.xdot, ref.xdot[0])
        assert np.array_equal(got.u, ref.u_applied[0])
        assert np.array_equal(body.state(), world.states[0])


def test_simbody_is_a_body_and_refuses_bad_input():
    sc = load_scenario("exp2")
    for rid in sc.robot_ids:
        body = SimBody.from_scenario(sc, rid)
        assert isinstance(body, Body)
        assert body.kind == sc.robots[sc.robot_ids.index(rid)].kind
        assert np.array_equal(body.state(), sc.initial_states()[sc.robot_ids.index(rid)])
    with pytest.raises(ValueError):
        body.apply([np.nan, 0.0], DT)
    with pytest.raises(ValueError):
        body.apply([0.0], DT)
    with pytest.raises(KeyError):
        SimBody.from_scenario(sc, "nobody")
    assert isinstance(body.state(), tuple)  # immutable: no caller can move the robot by writing to it


# --- the command inbox -----------------------------------------------------------------------


def _alive(box, instance=INST, name="allocator", gone=False):
    box.on_allocator_alive(
        FakeSample(
            Keys().alive("allocator", name, instance), b"", kind="SampleKind.DELETE" if gone else "SampleKind.PUT"
        )
    )


def _box(window=0.1):
    clock = [100.0]
    box = CommandInbox("r1", DropCounter(), window=window, clock=lambda: clock[0])
    _alive(box)
    return box, clock


def test_inbox_applies_only_commands_answering_its_own_fresh_states():
    """Freshness: a command answering a state the robot never sent, or one sent longer ago than the window
    (queued, delayed, replayed), is stale, whatever its seq; a far-ahead seq locks nobody out."""
    box, clock = _box(window=0.1)
    key = Keys().cmd("r1")
    box.sent(7, 100.0)
    box.on_command(FakeSample(key, encode(_cmd(0, seq=2**53, answers=99))))  # never sent: stale
    box.on_command(FakeSample(key, encode(_cmd(0, seq=2**53, answers=2**53))))
    assert box.take(0.0) is None and box.stale == 2 and box.drops.count() == 0
    box.on_command(FakeSample(key, encode(_cmd(0, seq=5, answers=7))))  # answers state 7, 0 s old
    assert box.take(0.0).seq == 5
    clock[0] = 100.2  # the same command again, delivered 0.2 s later (a frozen router's queue)
    box.on_command(FakeSample(key, encode(_cmd(0, seq=6, answers=7))))
    box.sent(8, 100.2)
    box.on_command(FakeSample(key, encode(_cmd(0, seq=1, answers=8))))  # a low seq after a high one: fine
    assert box.take(0.0).answers == 8 and box.stale == 3
    box.on_command(FakeSample(key, encode(_cmd(0, seq=9, answers=8))))  # the same state answered twice: the first wins
    assert box.take(0.0) is None and box.stale == 4
    # malformed payloads of every sort: counted, dropped, never a command
    for junk in (
        b"",
        b"\xc1",
        msgpack.packb([1, 2]),
        msgpack.packb({"v": 2, "type": "command"}),
        msgpack.packb(
            {
                "v": 2,
                "type": "command",
                "robot": "r1",
                "step": 1,
                "u": [float("nan"), 0.0],
                "instance": INST,
                "seq": 10,
                "answers": 8,
                "issued_at": 0.0,
            }
        ),
        encode(RobotState("r1", 0, 0, 0.0, "unicycle", [0, 0, 0], [0, 0, 0], [0, 0])),
        b"x" * (2 << 20),
        encode(_cmd(0, robot="r2", answers=8)),
    ):
        box.on_command(FakeSample(key, junk))
    box.on_command(FakeSample(key, b"", kind="SampleKind.DELETE"))
    assert box.take(0.0) is None and box.received == 2
    assert box.drops.count("cmd") == 9 and box.drops.count("cmd", "spoofed") == 1


def test_inbox_follows_one_allocator_instance_and_only_its_delete_matters():
    box, clock = _box(window=0.1)
    box.sent(1, 100.0)
    assert not box.offer(_cmd(0, answers=1, instance="nobody"))  # no token: not an allocator
    assert box.unbound == 1
    _alive(box, "f4ke", name="fake")
    assert box.offer(_cmd(0, answers=1)) and box.bound == INST  # bound to the first that commands
    box.sent(2, 100.01)
    assert not box.offer(_cmd(0, answers=2, instance="f4ke")) and box.unbound == 2  # another instance
    for name, inst in (("fake", "f4ke"), ("allocator", "0ther"), ("x", "y")):  # DELETEs of other names
        _alive(box, inst, name=name, gone=True)
    assert box.bound == INST and box.resets == 0
    assert box.offer(_cmd(0, answers=2, seq=1))
    _alive(box, gone=True)  # the bound instance's token goes: let go at once, command forgotten
    assert box.bound is None and box.resets == 1 and box.newest()[0] is None
    _alive(box, "n3w")
    box.sent(3, 100.02)
    assert not box.offer(_cmd(0, answers=3, instance=INST))  # the old instance is gone
    assert box.offer(_cmd(0, answers=3, instance="n3w")) and box.bound == "n3w"


def test_inbox_lets_go_of_a_silent_instance_after_the_window():
    """A token that stays (a frozen allocator, or someone holding its key) binds nobody for longer than
    the window: after that much silence the robot follows the instance that commands."""
    box, clock = _box(window=0.1)
    _alive(box, "n3w")
    box.sent(1, 100.0)
    assert box.offer(_cmd(0, answers=1)) and box.bound == INST
    clock[0] = 100.05
    box.sent(2, 100.05)
    assert not box.offer(_cmd(0, answers=2, instance="n3w"))  # INST commanded 0.05 s ago
    clock[0] = 100.2
    box.sent(3, 100.2)
    assert box.offer(_cmd(0, answers=3, instance="n3w")) and box.bound == "n3w"


def test_observers_see_each_state_put_each_command_received_and_the_allocator_going():
    states, cmds, gone = [], [], []
    obs = AgentObservers(
        state=[lambda m, t: states.append((m.step, t))],
        command=[lambda m, t: cmds.append((m.seq, t))],
        allocator_gone=[lambda: gone.append(1), lambda: 1 / 0],
    )  # a failing observer is harmless
    box = CommandInbox("r1", DropCounter(), obs)
    _alive(box)
    sent: list = []
    ag = Agent("r1", SimBody(Unicycle(), (0.0, 0.0, 0.0)), DT, box, sent.append, republish=10.0, seq0=100)
    t0 = time.monotonic()
    ag.lockstep_start()
    box.on_command(FakeSample(Keys().cmd("r1"), encode(_cmd(0, seq=4, answers=100))))
    box.on_command(FakeSample(Keys().cmd("r1"), encode(_cmd(0, seq=4, answers=100))))  # stale: still seen
    box.on_command(FakeSample(Keys().cmd("r1"), b"junk"))  # malformed: a drop, not a command
    assert ag.lockstep_poll(0.0) is True
    _alive(box, gone=True)  # the token of the instance it follows
    assert [m.step for m in sent] == [s for s, _ in states] == [0, 1]
    assert [seq for seq, _ in cmds] == [4, 4] and gone == [1]
    times = [t for _, t in states + cmds]
    assert all(t0 <= t <= time.monotonic() for t in times)
    assert cmds[0][1] <= states[1][1]  # the command arrived before the state it produced was put


# --- the agent's loops -----------------------------------------------------------------------


def _agent(watchdog=None, republish=10.0, model=None, x0=(0.0, 0.0, 0.0), realtime=False, clock=None):
    model = model or Unicycle()
    sent: list = []
    box = CommandInbox("r1", DropCounter())
    _alive(box)
    ag = Agent(
        "r1",
        SimBody(model, x0),
        DT,
        box,
        sent.append,
        watchdog=watchdog,
        republish=republish,
        realtime=realtime,
        seq0=100,
        **({} if clock is None else {"clock": clock}),
    )
    if clock is not None:
        box.clock = clock
    return ag, box, sent


def test_lockstep_one_command_one_step_and_never_twice():
    ag, box, sent = _agent()
    ref = SimBody(Unicycle(), (0.0, 0.0, 0.0))
    ag.lockstep_start()
    assert [(m.step, m.seq, m.x) for m in sent] == [(0, 100, (0.0, 0.0, 0.0))]
    assert sent[0].u == (0.0, 0.0) and sent[0].xdot == (0.0, 0.0, 0.0)
    assert ag.lockstep_poll(0.0) is False  # no command: no motion
    box.offer(_cmd(0, (0.1, 0.5), seq=0, answers=100))
    assert ag.lockstep_poll(0.0) is True
    step = ref.apply(np.array([0.1, 0.5]), DT)
    assert sent[-1].step == 1 and sent[-1].seq == 101 and sent[-1].x == tuple(step.x)
    assert sent[-1].xdot == tuple(step.xdot) and sent[-1].u == (0.1, 0.5)
    # the allocator re-sends step 0's command (fresh seq, same answered state): already applied, stale
    box.offer(_cmd(0, (0.1, 0.5), seq=1, answers=100))
    assert ag.lockstep_poll(0.0) is False and ag.step == 1
    assert box.stale == 1 and box.drops.count() == 0
    # a command for a later step answering the current state (the allocator renumbers): applied
    box.offer(_cmd(7, (0.4, 0.0), seq=2, answers=101))
    assert ag.lockstep_poll(0.0) is True and ag.step == 8 and sent[-1].step == 8
    assert sent[-1].u == (0.2, 0.0)  # saturated to v_max
    box.offer(_cmd(3, seq=3, answers=101))
    assert ag.lockstep_poll(0.0) is False and ag.step == 8
    # a new allocator instance, after the old one's token went away: its step 0 is accepted
    _alive(box, gone=True)
    _alive(box, "n3w")
    box.offer(_cmd(0, (0.0, 0.0), seq=0, answers=102, instance="n3w"))
    assert ag.lockstep_poll(0.0) is True and ag.step == 1
    assert ag.applied == 3


def test_lockstep_republishes_and_reports_rest_after_the_watchdog():
    clock = ManualClock()  # the agent's own clock, moved by the test: no race against real sleeps
    ag, box, sent = _agent(watchdog=0.05, republish=0.01, clock=clock)
    ag.lockstep_start()
    box.offer(_cmd(0, (0.1, 0.0), seq=0, answers=100))
    ag.lockstep_poll(0.0)
    moved = sent[-1]
    clock.advance(0.02)  # past the republish period, within the watchdog's
    ag.lockstep_poll(0.0)  # re-published as it is (a new seq): the allocator may have missed it
    assert sent[-1].x == moved.x and sent[-1].u == moved.u and sent[-1].seq == moved.seq + 1
    clock.advance(0.06)  # past the watchdog's
    ag.lockstep_poll(0.0)
    assert sent[-1].step == moved.step and sent[-1].x == moved.x  # same state, but now at rest
    assert sent[-1].u == (0.0, 0.0) and sent[-1].xdot == (0.0, 0.0, 0.0) and ag.watchdog_trips == 1
    # a command answering any state of this step (the republished ones included) is applied
    box.offer(_cmd(1, (0.1, 0.0), seq=1, answers=moved.seq + 1))
    assert ag.lockstep_poll(0.0) is True and ag.step == 2


def test_lockstep_reports_rest_when_the_watchdog_expires_not_at_the_next_republish():
    ag, box, sent = _agent(watchdog=0.05, republish=10.0)
    ag.lockstep_start()
    box.offer(_cmd(0, (0.1, 0.0), seq=0, answers=100))
    ag.lockstep_poll(0.0)
    polls = 0
    while ag.watchdog_trips == 0 and polls < 5:
        ag.lockstep_poll(30.0)  # wakes at the watchdog deadline, not after 30 s or the 10 s republish
        polls += 1
    # no wall-clock bound (a loaded machine may wake late): one poll sufficed, and the trip came no
    # earlier than the watchdog period after the command
    assert ag.watchdog_trips == 1 and polls == 1
    assert time.monotonic() - ag._last_cmd >= 0.05
    assert sent[-1].u == (0.0, 0.0) and sent[-1].step == 1 and len(sent) == 3


def test_realtime_watchdog_ages_a_command_by_the_state_it_answers():
    clock = [50.0]
    ag, box, sent = _agent(watchdog=0.1, realtime=True)
    ag.clock = box.clock = lambda: clock[0]
    ag.publish(0.0)  # seq 100 at t = 50.0
    assert sent[-1].step == -1
    box.offer(_cmd(-1, (0.2, 0.0), seq=0, answers=100))
    ag.realtime_tick(50.05)  # answers a state 0.05 s old: applied
    assert sent[-1].u == (0.2, 0.0) and ag.watchdog_trips == 0
    x_moving = sent[-1].x
    ag.realtime_tick(50.11)  # its state is 0.11 s old > 0.1 s, however recently it arrived: zero velocity
    assert sent[-1].u == (0.0, 0.0) and sent[-1].xdot == (0.0, 0.0, 0.0) and sent[-1].x == x_moving
    ag.realtime_tick(50.15)
    assert ag.watchdog_trips == 1 and ag.applied == 1
    clock[0] = 50.2  # a command delivered now, answering the state of t = 50.0: never applied
    assert not box.offer(_cmd(-1, (0.1, 0.0), seq=1, answers=100)) and box.stale == 1
    assert box.offer(_cmd(-1, (0.1, 0.0), seq=2, answers=sent[-1].seq))  # the newest state (t = 50.15)
    ag.realtime_tick(50.21)
    assert sent[-1].u == (0.1, 0.0)


def test_realtime_exit_stats_time_the_stops_resumes_and_stale_commands_applied():
    """The fault report's inputs (mrta/launch/fault_report.py): the tick times of the zero-velocity onset and
    of the first fresh command after it; a command whose issued_at is older than the watchdog when it is
    first applied counts once as stale applied, however many periods it is applied for."""
    ag, box, sent = _agent(watchdog=0.1, realtime=True)
    now = time.monotonic()
    ag.publish(0.0, now=now)
    box.offer(Command("r1", -1, [0.2, 0.0], INST, 0, sent[-1].seq, time.time()), now)
    ag.realtime_tick(now + 0.01)
    ag.realtime_tick(now + 0.2)  # stopped
    # answering a fresh state, but issued 5 s ago by the allocator's clock (the launcher's one-host check)
    box.offer(Command("r1", -1, [0.2, 0.0], INST, 1, sent[-1].seq, time.time() - 5.0), now + 0.25)
    ag.realtime_tick(now + 0.26)
    ag.realtime_tick(now + 0.29)
    st = ag.stats()
    assert st["stops_at"] == [now + 0.2] and st["resumes_at"] == [now + 0.01, now + 0.26]
    assert st["stale_applied"] == 1 and st["stale_applied_at"] == [now + 0.26]
    assert st["robot"] == "r1" and st["watchdog_trips"] == 1 and st["dropped"] == {}
    assert st["started_at"] <= now and st["ended_at"] >= now


# --- one agent over zenoh ---------------------------------------------------------------------


def test_agent_over_zenoh_moves_only_on_valid_commands_and_stops_cleanly():
    ep = loopback_endpoint()
    keys = Keys("t-agent")
    states: queue.Queue = queue.Queue()
    ready = threading.Event()
    stop = threading.Event()
    body = SimBody(Unicycle(), (0.5, 0.0, 0.0))
    drops = DropCounter()
    with open_router(ep), zenoh.open(zenoh_config("client", [ep])) as s:
        s.declare_subscriber(keys.state("r1"), lambda smp: states.put(smp.payload.to_bytes()))
        th = threading.Thread(
            target=agent_main,
            kwargs=dict(
                conf=zenoh_config("client", [ep]),
                robot_id="r1",
                body=body,
                dt=DT,
                team="t-agent",
                republish=0.05,
                stop=stop,
                ready=lambda _: ready.set(),
                drops=drops,
            ),
        )
        th.start()
        try:
            assert ready.wait(HANG_GUARD)
            from mrta.wire import decode

            def next_state(timeout=HANG_GUARD):
                return decode(states.get(timeout=timeout), RobotState)

            first = next_state()
            assert first.step == 0 and first.x == (0.5, 0.0, 0.0)
            pub = s.declare_publisher(keys.cmd("r1"))
            wait_matched(pub)  # the junk is put once the router routes it to the agent (else it is lost, uncounted)
            token = s.liveliness().declare_token(keys.alive("allocator", "allocator", INST))
            junk = [
                b"",
                b"\x00garbage",
                msgpack.packb({"v": 2}),
                encode(_cmd(0, seq=0, robot="r2")),
                msgpack.packb(
                    {
                        "v": 2,
                        "type": "command",
                        "robot": "r1",
                        "step": 0,
                        "u": [1e309, 0.0],
                        "instance": INST,
                        "seq": 1,
                        "answers": first.seq,
                        "issued_at": 0.0,
                    }
                ),
                encode(_cmd(0, seq=0, answers=first.seq))[:-3].replace(b"\xa1v\x02", b"\xa1v\x01"),
            ]
            for j in junk:
                pub.put(j)
            s.put(keys.cmd("r2"), encode(_cmd(0, seq=2, robot="r2")))  # someone else's command
            time.sleep(0.3)
            st = first
            while not states.empty():  # re-published, never moved
                st = next_state()
                assert st.step == 0 and st.x == (0.5, 0.0, 0.0)
            pub.put(encode(_cmd(0, (0.2, 0.0), seq=3, answers=first.seq - 1)))  # a state it never sent: stale
            deadline = time.monotonic() + HANG_GUARD
            moved, seq = None, 4
            while moved is None and time.monotonic() < deadline:
                # each state answered, as an allocator does: one that comes after the token reached the agent,
                # within its freshness window, moves it (a loaded host may delay either)
                pub.put(encode(_cmd(0, (0.2, 0.0), seq=seq, answers=st.seq)))
                st, seq = next_state(), seq + 1
                moved = st if st.step == 1 else None
            assert moved is not None and moved.x[0] == pytest.approx(0.5 + 0.2 * DT)
            assert drops.count("cmd") == len(junk)  # the r2 key is not ours: never even seen
            token.undeclare()
        finally:
            stop.set()
            th.join(HANG_GUARD)
            assert not th.is_alive()  # it ends by itself on stop (how fast is no test's business)


# --- real time: the command filtered ahead of its tick ----------------------------------------


class _CountingGuard:
    """A guard that halves the input and notes the states it filtered at (as agents/guard.py's RobotGuard is called)."""

    def __init__(self):
        self.calls, self.drains = [], 0

    def __call__(self, u, x):
        self.calls.append(tuple(x))
        return (u[0] / 2, u[1] / 2)

    def drain(self):
        self.drains += 1


class _DriftingBody(SimBody):
    """A body whose measured state moves between applies (a real robot's odometry)."""

    def drift(self):
        self._x = (self._x[0] + 1e-3,) + tuple(self._x[1:])


def _rt_agent(body=None):
    clock = [50.0]
    guard = _CountingGuard()
    sent: list = []
    box = CommandInbox("r1", DropCounter(), clock=lambda: clock[0])
    _alive(box)
    ag = Agent(
        "r1",
        body or SimBody(Unicycle(), (0.0, 0.0, 0.0)),
        DT,
        box,
        sent.append,
        watchdog=0.1,
        realtime=True,
        guard=guard,
        seq0=100,
        clock=lambda: clock[0],
    )
    ag.publish(0.0)
    return ag, box, guard, sent, clock


def test_a_command_filtered_before_its_tick_is_applied_as_filtered_then():
    ag, box, guard, sent, clock = _rt_agent()
    v0 = box.version
    assert box.offer(_cmd(-1, (0.2, 0.4), seq=0, answers=100)) and box.version == v0 + 1
    x0 = ag.body.state()
    ag.prepare()
    ag.prepare()  # idempotent: the same command, the same state
    assert guard.calls == [x0]
    ag.realtime_tick(50.03)
    assert guard.calls == [x0]  # the tick did not filter again
    ref = SimBody(Unicycle(), (0.0, 0.0, 0.0)).apply((0.1, 0.2), DT)
    assert sent[-1].u == tuple(ref.u) and sent[-1].x == tuple(ref.x)  # the guard's answer, applied
    # the same command held for a second period: the body has moved, so it is filtered again at that state
    ag.realtime_tick(50.06)
    assert guard.calls == [x0, tuple(ref.x)]
    # a command that arrives after the last prepare is filtered at its tick
    box.sent(200, 50.06)
    assert box.offer(_cmd(-1, (0.2, 0.0), seq=1, answers=200))
    x1 = ag.body.state()
    ag.realtime_tick(50.09)
    assert guard.calls[-1] == x1 and sent[-1].u == (0.1, 0.0)


def test_a_command_filtered_before_its_tick_is_filtered_again_if_the_body_moved_meanwhile():
    ag, box, guard, sent, clock = _rt_agent(_DriftingBody(Unicycle(), (0.0, 0.0, 0.0)))
    box.offer(_cmd(-1, (0.2, 0.4), seq=0, answers=100))
    ag.prepare()
    ag.body.drift()
    ag.realtime_tick(50.03)
    assert len(guard.calls) == 2 and guard.calls[1] == (1e-3, 0.0, 0.0)  # against the state it moves from


def test_a_command_filtered_ahead_never_outlives_the_watchdog():
    ag, box, guard, sent, clock = _rt_agent()
    box.offer(_cmd(-1, (0.2, 0.4), seq=0, answers=100))
    ag.realtime_tick(50.03)
    box.sent(200, 50.03)
    clock[0] = 50.04
    box.offer(_cmd(-1, (0.2, 0.4), seq=1, answers=200))
    ag.prepare()
    ag.realtime_tick(50.14)  # its state is 0.11 s old: zero velocity, whatever was filtered
    assert sent[-1].u == (0.0, 0.0) and ag.watchdog_trips == 1 and ag.applied == 1 and guard.drains == 1


class _Waits:
    """The real-time loop's clock and waits, simulated: `sleep` and `wait_newer` move the clock (noted as the
    loop's wake-ups); a command scheduled with `at` is offered when the clock passes its time."""

    def __init__(self, ag, box, clock):
        self.ag, self.box, self.clock = ag, box, clock
        self.wakes: list = []  # (what woke the loop, clock then)
        self.arrivals: list = []  # (time, command)
        box.wait_newer = self.wait_newer

    def monotonic(self):
        return self.clock[0]

    def sleep(self, s):
        self.clock[0] += s
        self.wakes.append(("sleep", self.clock[0]))

    def wait_newer(self, version, timeout):
        until = self.clock[0] + timeout
        if self.arrivals and self.arrivals[0][0] <= until:
            t, cmd = self.arrivals.pop(0)
            self.clock[0] = max(self.clock[0], t)
            self.box.offer(cmd)
            self.wakes.append(("command", self.clock[0]))
        else:
            self.clock[0] = until
            self.wakes.append(("timeout", until))
        return self.box.version


def _between_ticks(monkeypatch, held=None, arrives=None, tick=50.0 + DT, guarded=True):
    """One wait of the real-time loop from 50.0 to its tick (prepare half a period before it); `held`: a command
    accepted before; `arrives`: (time, command) offered meanwhile. (loop wake-ups, states the guard filtered at)"""
    import mrta.agents.node.loop as agent_mod

    ag, box, guard, sent, clock = _rt_agent()
    if not guarded:
        ag.guard = None
    if held is not None:
        assert box.offer(held)
    waits = _Waits(ag, box, clock)
    if arrives is not None:
        waits.arrivals.append(arrives)
    monkeypatch.setattr(agent_mod, "time", waits)
    filtered_at = []
    prepare = ag.prepare
    ag.prepare = lambda: (prepare(), filtered_at.append((clock[0], len(guard.calls))))
    agent_mod._until_tick(ag, box, tick, tick - DT / 2, threading.Event())
    assert clock[0] >= tick
    return waits.wakes, [t for t, n in filtered_at if n], guard.calls


def test_an_idle_agent_wakes_once_a_period_at_its_tick(monkeypatch):
    wakes, filtered, calls = _between_ticks(monkeypatch)
    assert wakes == [("timeout", 50.0 + DT)] and calls == []


def test_a_held_command_is_filtered_half_a_period_before_the_tick_and_the_loop_wakes_twice(monkeypatch):
    wakes, filtered, calls = _between_ticks(monkeypatch, held=_cmd(-1, (0.2, 0.4), answers=100))
    assert [w for w, _ in wakes] == ["sleep", "timeout"] and wakes[0][1] == pytest.approx(50.0 + DT / 2)
    assert len(calls) == 1 and filtered[0] == pytest.approx(50.0 + DT / 2)


def test_a_command_held_but_stale_at_the_tick_is_not_filtered(monkeypatch):
    # its state was sent at 50.0 and the watchdog is 0.1 s: at a tick at 50.15 the tick applies zero
    wakes, filtered, calls = _between_ticks(monkeypatch, held=_cmd(-1, (0.2, 0.4), answers=100), tick=50.15)
    assert wakes == [("timeout", 50.15)] and calls == []


def test_a_command_arriving_early_is_filtered_only_from_the_prepare_time_on(monkeypatch):
    wakes, filtered, calls = _between_ticks(monkeypatch, arrives=(50.005, _cmd(-1, (0.2, 0.4), answers=100)))
    assert [w for w, _ in wakes] == ["command", "sleep", "timeout"]
    assert len(calls) == 1 and filtered[0] == pytest.approx(50.0 + DT / 2)


def test_a_command_arriving_after_the_prepare_time_is_filtered_as_it_arrives(monkeypatch):
    wakes, filtered, calls = _between_ticks(monkeypatch, arrives=(50.025, _cmd(-1, (0.2, 0.4), answers=100)))
    assert [w for w, _ in wakes] == ["command", "timeout"] and len(calls) == 1
    assert filtered[0] == pytest.approx(50.025)


def test_without_a_guard_the_loop_sleeps_to_its_tick_whatever_arrives(monkeypatch):
    wakes, filtered, calls = _between_ticks(
        monkeypatch, arrives=(50.005, _cmd(-1, (0.2, 0.4), answers=100)), guarded=False
    )
    assert wakes == [("sleep", pytest.approx(50.0 + DT))] and calls == []


def test_the_inbox_version_counts_only_commands_it_accepts():
    box, clock = _box(window=0.1)
    box.sent(1, 100.0)
    v = box.version
    assert not box.offer(_cmd(0, answers=99))  # stale
    assert not box.offer(_cmd(0, answers=1, instance="nobody"))  # unbound
    assert box.wait_newer(v, 0.0) == v
    assert box.offer(_cmd(0, answers=1))
    assert box.wait_newer(v, 0.0) == v + 1


def test_a_command_accepted_from_another_thread_wakes_the_real_time_wait():
    box, clock = _box(window=0.1)
    box.sent(1, 100.0)
    v = box.version
    got, waiting, bell = [], threading.Event(), box._bell

    class _Bell:  # the inbox's doorbell, saying when the waiter is at it
        def acquire(self, *a):
            waiting.set()
            return bell.acquire(*a)

        def release(self):
            bell.release()

    box._bell = _Bell()
    waiter = threading.Thread(target=lambda: got.append(box.wait_newer(v, 600.0)))
    waiter.start()
    assert waiting.wait(600.0)
    assert box.offer(_cmd(0, answers=1))  # as zenoh's callback thread does
    waiter.join(600.0)
    assert got == [v + 1]  # woken by the command (the timeout is ten minutes)
    assert box.wait_newer(v + 1, 0.0) == v + 1  # nothing newer: a zero wait returns at once, unchanged
