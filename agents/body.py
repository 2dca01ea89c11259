"""A robot's body: the interface between the agent process and whatever moves (simulator or hardware).

The agent (agents/node/) only ever talks to a `Body`: `kind`, `model` (its nominal model with its own
limits, which the agent announces and the allocator plans with), `state()`, `apply(u, dt) -> BodyStep`
(hold u for dt, return the measurement at the end, saturated to the body's limits), `stop()`, and
optionally `close()` and `realtime_only`. The contract in full, for driver authors: docs/driver.md;
bodies are chosen by name (agents/bodies.py).

`SimBody` is the simulated robot: the scenario's nominal model plus the world's disturbance regions,
stepped by mrta.sim.dynamics.true_step exactly as mrta.sim.world.World steps it, so a lock-step team of
SimBodies moves bit for bit like the embedded run; in plain floats (an agent with it never loads numpy).
A body with a battery also has `charge() -> float | None` (J; None: no reading now): the agent puts it in
its states (docs/protocol.md sec. 3.2), and the allocator's persistification barrier plans with it
(docs/method.md sec. 13); a body without it has no battery as far as mrta knows. An optional `begin()` is
called once, at the robot's first command (its team's run starts there): a simulated battery drains from
then on only, never while the agent waits for the team to start.
`BodyStep.xdot` is the measured derivative (x_next - x) / dt with the heading difference wrapped (what
the learner fits disturbances to); `BodyStep.measured` is False when the body has no fresh measurement
(it has stopped the robot, and the agent publishes no state for it).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

from mrta.sim.battery import Battery, Station, body_charge_step
from mrta.sim.dynamics import DisturbanceRegion, true_step
from mrta.sim.kinds import ROBOT_KINDS, RobotModel


@dataclass(frozen=True)
class BodyStep:
    x: Sequence[float]  # state at the end of the interval, n floats
    xdot: Sequence[float]  # measured derivative over the interval, n floats
    u: Sequence[float]  # input actually applied (saturated), 2 floats
    measured: bool = True  # False: no fresh measurement (the robot was stopped; x is the last known state)


@runtime_checkable
class Body(Protocol):
    kind: str
    model: RobotModel

    def state(self) -> Sequence[float]: ...

    def apply(self, u: Sequence[float], dt: float) -> BodyStep: ...

    def stop(self) -> None: ...


class SimBody:
    """A simulated robot: nominal model + the true (disturbed) dynamics of sim.world."""

    def __init__(
        self,
        model: RobotModel,
        x0,
        regions: Sequence[DisturbanceRegion] = (),
        battery: Battery | None = None,
        stations: Sequence[Station] = (),
    ):
        self.model = model
        self.battery, self.stations = battery, tuple(stations)
        self._charge = battery.start if battery is not None else None
        self.running = False  # begin(): the team's run has started (the battery drains from then on)
        self.kind = model.kind
        self.regions = tuple(regions)
        self._x = tuple(float(v) for v in x0)
        if len(self._x) != model.n_state:
            raise ValueError(f"state shape ({len(self._x)},), {model.kind} needs ({model.n_state},)")

    @classmethod
    def from_scenario(cls, scenario, robot_id: str) -> SimBody:
        """The body of robot `robot_id` of a mrta.config.Scenario, at its initial state."""
        ids = scenario.robot_ids
        if robot_id not in ids:
            raise KeyError(robot_id)
        k = ids.index(robot_id)
        from mrta.config.batteries import stations

        spec = scenario.robots[k]
        kind = ROBOT_KINDS[spec.kind]
        return cls(
            kind(),
            kind.pose_state(spec.x, spec.y, spec.theta),
            scenario.world_regions(),
            spec.battery,
            stations(scenario),
        )

    def state(self) -> tuple:
        return self._x

    def apply(self, u, dt: float) -> BodyStep:
        u = tuple(float(v) for v in u)
        if len(u) != 2 or not all(math.isfinite(v) for v in u):
            raise ValueError(f"input must be 2 finite numbers, got {u!r}")
        step = true_step(self.model, self._x, u, dt, self.regions)
        if self.running and self.battery is not None and self._charge is not None:  # as mrta.sim.world.World does
            self._charge = body_charge_step(self.model, self.battery, self._charge, self._x, step.u, dt, self.stations)
        self._x = step.x
        return BodyStep(step.x, step.xdot, step.u)

    def begin(self) -> None:
        """The team's run starts (the robot's first command): the battery drains from the next apply on."""
        self.running = True

    def charge(self) -> float | None:
        """The battery's charge (J), None without a battery."""
        return self._charge

    def stop(self) -> None:
        pass  # a simulated body has no velocity between apply() calls


def sim_body(scenario, robot_id: str) -> SimBody:
    """The `sim` body factory (agents/bodies.py): the scenario's simulated robot; it takes no options."""
    try:
        return SimBody.from_scenario(scenario, robot_id)
    except KeyError:
        raise ValueError(f"robot {robot_id!r} is not in the scenario") from None
