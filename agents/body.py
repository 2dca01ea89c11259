"""A robot's body: the interface between the agent process and whatever moves (simulator or hardware).

A driver author's guide is docs/driver.md; bodies are chosen by name (agents/bodies.py).

The agent (agents/node/) only ever talks to a `Body`; it knows nothing of
the physics. `SimBody` is the simulated robot: the scenario's nominal model
plus the world's disturbance regions, stepped by mrta.sim.dynamics.true_step exactly as
mrta.sim.world.World steps it (so a lock-step team of SimBodies moves bit for bit
like the embedded run's World), in plain floats (an agent with the simulated body
never loads numpy). A hardware driver implements the same four members:

    kind                   a name in mrta.sim.kinds.ROBOT_KINDS ("unicycle", "single_integrator"): the state layout
    model                  the robot's nominal model with its own limits (mrta.sim.robots), e.g.
                           Unicycle(v_max=0.22, omega_max=2.84) for a TurtleBot3: the agent
                           announces it, the allocator plans with it
    state() -> x           the current measured state: n floats (a tuple, a list or an array of shape (n,))
    apply(u, dt) -> BodyStep
                           hold the input u (native units: [v, omega] or [vx, vy]) for dt
                           seconds and return the measurement at the end. The simulator
                           integrates at once (the agent's loop paces real time); a driver
                           sends u, waits until dt has passed since its previous apply and
                           reads its sensors (the agent's loop then finds no time left to
                           sleep). The body saturates u to its own limits and reports what
                           it really applied.
    stop()                 zero velocity now (watchdog, shutdown); idempotent
    close()                (optional) release the hardware; called once at exit, after stop()
    realtime_only          (optional, default False) True for a body whose physics does not pause:
                           the agent then refuses lock-step

`BodyStep.xdot` is the *measured* derivative (x_next - x) / dt with the heading
difference wrapped, as World computes it: what the learner fits disturbances to.
`BodyStep.measured` is False when the body has no fresh measurement (a sensor went
silent): the body has stopped the robot, and the agent publishes no state for it.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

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

    def __init__(self, model: RobotModel, x0, regions: Sequence[DisturbanceRegion] = ()):
        self.model = model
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
        spec = scenario.robots[k]
        kind = ROBOT_KINDS[spec.kind]
        return cls(kind(), kind.pose_state(spec.x, spec.y, spec.theta), scenario.world_regions())

    def state(self) -> tuple:
        return self._x

    def apply(self, u, dt: float) -> BodyStep:
        u = tuple(float(v) for v in u)
        if len(u) != 2 or not all(math.isfinite(v) for v in u):
            raise ValueError(f"input must be 2 finite numbers, got {u!r}")
        step = true_step(self.model, self._x, u, dt, self.regions)
        self._x = step.x
        return BodyStep(step.x, step.xdot, step.u)

    def stop(self) -> None:
        pass  # a simulated body has no velocity between apply() calls


def sim_body(scenario, robot_id: str) -> SimBody:
    """The `sim` body factory (agents/bodies.py): the scenario's simulated robot; it takes no options."""
    try:
        return SimBody.from_scenario(scenario, robot_id)
    except KeyError:
        raise ValueError(f"robot {robot_id!r} is not in the scenario") from None
