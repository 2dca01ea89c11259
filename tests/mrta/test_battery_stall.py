"""The barrier's stall margin (docs/method.md sec. 13): a robot stopped on its way to the station (its watchdog, on
a loaded host) drains drain_idle where the barrier assumed it drives home; `stall` (s) keeps drain_idle x stall in
hand for it.

A scripted embedded run, deterministic by steps: one robot works 1.2 m from the station; from the step it starts
charging its commands are withheld (zero input, as its watchdog applies) for STOPPED seconds. With stall = STOPPED
its charge never reaches zero; the same script with stall = 0 runs it out, so the margin is what saves it."""

from __future__ import annotations

import numpy as np
import pytest

from mrta.config.scenario import parse_scenario
from mrta.run.embedded import run_embedded
from mrta.run.trace import robot_series
from mrta.sim.battery import Battery
from mrta.sim.world import World

DT = 0.033
STOPPED = 15.0  # s without commands, from the step the robot starts charging


def _scenario(stall: float):
    battery = {"capacity": 60.0, "start": 55.0, "drain_idle": 1.0, "drain_per_input": 2.0, "charge_rate": 4.0}
    return parse_scenario(
        {
            "name": "stall",
            "duration": 60.0,
            "dt": DT,
            "gamma": {"gain": 0.2},
            "battery": {"robots": "all", **battery, "reserve": 2.0, "gain": 1.0, "stall": stall},
            "robots": [{"id": "r1", "kind": "unicycle", "x": 0.0, "y": 0.5, "theta": 1.57}],
            "tasks": [
                {"id": "work", "goal": [0.0, 0.6], "pi_star": 1.0},
                {"id": "station", "kind": "charge", "station": [0.0, -0.6]},
            ],
        },
        "stall",
    )


def _run(stall: float, monkeypatch, withheld_from: int | None):
    if withheld_from is not None:
        step = World.step

        def withheld(self, u, dt=DT):
            u = np.array(u, dtype=float)
            if withheld_from <= self.k < withheld_from + round(STOPPED / DT):
                u[:] = 0.0  # no command: the robot stands, draining drain_idle
            return step(self, u, dt)

        monkeypatch.setattr(World, "step", withheld)
    rs = robot_series(run_embedded(_scenario(stall), "baseline").trace.arrays(), "r1")
    monkeypatch.undo()
    return rs


@pytest.mark.parametrize("stall", [STOPPED, 0.0])
def test_commands_withheld_on_the_way_home_for_stall_seconds_never_empty_the_battery(stall, monkeypatch):
    free = _run(stall, monkeypatch, None)
    going = int(np.flatnonzero(free["task"] == "station")[0])  # the step it starts charging
    assert np.hypot(free["px"][going], free["py"][going] + 0.6) > 1.0  # far from the station then
    rs = _run(stall, monkeypatch, going)
    least = float(np.min(rs["charge"]))
    if stall:
        assert least > 0.0, least
        assert float(np.max(rs["charge"][going:])) > least + 10.0  # it got home and charged
    else:
        assert least == 0.0, least  # without the margin the same stop runs it out


def test_the_stall_margin_is_read_checked_and_defaults():
    b = _scenario(3.0).robots[0].battery
    assert b.stall == 3.0
    assert Battery.from_table({"capacity": 60.0, "charge_rate": 1.0}, "battery.").stall == 0.0
    for bad in (-1.0, 1e5, "long"):
        with pytest.raises(Exception, match="stall"):
            Battery.from_table({"capacity": 60.0, "charge_rate": 1.0, "stall": bad}, "battery.")
    with pytest.raises(Exception, match="battery.stall"):  # the margin would leave no room below leave
        Battery.from_table({"capacity": 60.0, "drain_idle": 1.0, "charge_rate": 1.0, "stall": 58.0}, "battery.")
