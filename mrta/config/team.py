"""What the allocator is built from a scenario: its TeamConfig and its AdaptiveAllocator (imported lazily: a robot
process reads scenarios but needs no solver)."""

from __future__ import annotations

from mrta.config.scenario import Scenario
from mrta.sim.lazy import np  # numpy at first use


def team_config(scenario: Scenario, mode: str):
    """The allocator's TeamConfig for this scenario in `mode` (robust | baseline)."""
    from mrta.allocator.team_config import TeamConfig  # here: a robot process reads scenarios but needs no solver

    return TeamConfig(
        tasks=scenario.task_set(),
        pi_star=np.array([t.pi_star for t in scenario.tasks]),
        T=np.array([t.T for t in scenario.tasks]),
        params=scenario.params,
        gamma=scenario.gamma,
        beta=scenario.beta,
        dt=scenario.dt,
        mode=mode,
        capabilities={  # a joining robot's: its kind's
            **{kind: dict(caps) for kind, caps in scenario.kind_capabilities},
            **{r.id: dict(r.capabilities) for r in scenario.robots if r.capabilities},
        },
        allow_idle=scenario.allow_idle,
        parks={
            **dict(scenario.kind_parks),
            **{r.id: r.park for r in scenario.robots if r.park},
        },  # a guest's: its kind's
    )


def scenario_allocator(scenario: Scenario, mode: str):
    """The scenario's AdaptiveAllocator: its tasks (completion rules, specializations) and robots' initial s."""
    from mrta.allocator.controller import AdaptiveAllocator

    s0 = scenario.initial_specializations()
    return AdaptiveAllocator(
        team_config(scenario, mode),
        {rid: s0[i] for i, rid in enumerate(scenario.robot_ids)},
        specs=scenario.tasks,
        batteries={  # a joining robot's: its kind's
            **dict(scenario.kind_batteries),
            **{r.id: r.battery for r in scenario.robots if r.battery is not None},
        },
    )
