"""A simulated body's battery drains only once its team runs (agents/body.py `begin`, docs/method.md sec. 13).

The agent's loops driven by hand on an injected clock (no real sleep): a real-time agent ticks from its own start,
and before its first command its body must hold its charge, however long the team takes to start; from the first
command on it drains by the model, at the idle rate when its watchdog stops it. Lock-step alike.
"""

from __future__ import annotations

import math

import pytest
from kit import FakeSample, ManualClock

from mrta.agents.body import SimBody
from mrta.agents.node.inbox import CommandInbox
from mrta.agents.node.loop import Agent
from mrta.sim.battery import Battery, Station
from mrta.sim.robots import Unicycle
from mrta.wire import Command, DropCounter, Keys

DT = 0.033
INST = "a11ce"
BATTERY = Battery(capacity=50.0, start=35.0, drain_idle=1.0, drain_per_input=2.0, charge_rate=4.0, reserve=2.0)
FAR = Station(1.0, 1.0, 0.08)  # the robot never reaches it here: it only drains


def _agent(realtime: bool):
    clock = ManualClock()
    box = CommandInbox("r1", DropCounter(), clock=clock)
    box.on_allocator_alive(FakeSample(Keys().alive("allocator", "allocator", INST), b"", kind="SampleKind.PUT"))
    body = SimBody(Unicycle(), (0.0, 0.0, 0.0), battery=BATTERY, stations=[FAR])
    sent: list = []
    ag = Agent("r1", body, DT, box, sent.append, watchdog=0.1, realtime=realtime, seq0=100, clock=clock)
    return ag, box, body, sent, clock


def _cmd(u, seq: int, answers: int, step: int = -1) -> Command:
    return Command("r1", step, list(u), INST, seq, answers, 0.0)


@pytest.mark.parametrize("wait_ticks", [1, 30, 1000])  # up to 33 s of a loaded start
def test_a_realtime_body_holds_its_charge_until_its_first_command(wait_ticks):
    ag, box, body, sent, clock = _agent(realtime=True)
    ag.publish(0.0)
    for _ in range(wait_ticks):  # the team is not running yet: no command comes
        ag.realtime_tick(clock.advance(DT))
    assert body.charge() == BATTERY.start and sent[-1].charge == BATTERY.start
    # a command answering a state older than the watchdog is never applied: it does not start the run either
    clock.advance(0.2)
    assert not box.offer(_cmd((0.1, 0.0), seq=0, answers=100))
    ag.realtime_tick(clock.advance(DT))
    assert body.charge() == BATTERY.start
    box.offer(_cmd((0.1, 0.0), seq=1, answers=sent[-1].seq))
    ag.realtime_tick(clock.advance(DT))  # the run starts: this period drains by the model
    moving = BATTERY.start - DT * (BATTERY.drain_idle + BATTERY.drain_per_input * 0.1)
    assert body.charge() == pytest.approx(moving, abs=1e-12) and sent[-1].charge == body.charge()
    ag.realtime_tick(clock.advance(0.2))  # no fresh command: the watchdog stops it
    for _ in range(9):  # and a stopped robot drains at the idle rate
        ag.realtime_tick(clock.advance(DT))
    assert ag.watchdog_trips == 1
    assert body.charge() == pytest.approx(moving - 10 * DT * BATTERY.drain_idle, abs=1e-12)


def test_a_lockstep_body_drains_per_step_and_never_between_steps():
    ag, box, body, sent, clock = _agent(realtime=False)
    ag.lockstep_start()
    for _ in range(50):  # waiting for step 0's command, republishing
        clock.advance(0.25)
        assert ag.lockstep_poll(0.0) is False
    assert body.charge() == BATTERY.start
    box.offer(_cmd((0.0, 0.0), seq=0, answers=sent[-1].seq, step=0))
    assert ag.lockstep_poll(0.0) is True
    assert body.charge() == pytest.approx(BATTERY.start - DT * BATTERY.drain_idle, abs=1e-12)
    clock.advance(5.0)  # a long pause between steps (the watchdog stops it): a lock-step clock does not run
    ag.lockstep_poll(0.0)
    assert ag.watchdog_trips == 1 and body.charge() == pytest.approx(BATTERY.start - DT * BATTERY.drain_idle)


def test_a_body_told_nothing_never_drains_and_begin_starts_the_drain():
    body = SimBody(Unicycle(), (0.0, 0.0, 0.0), battery=BATTERY, stations=[FAR])
    body.apply((0.2, 0.0), DT)
    assert body.charge() == BATTERY.start
    body.begin()
    body.apply((0.2, 0.0), DT)
    assert math.isclose(body.charge(), BATTERY.start - DT * (1.0 + 2.0 * 0.2), abs_tol=1e-12)
