"""Paper-like random MIQP instances (used by the tests and `mrta bench solver`).

Robots are unicycles placed uniformly in the Robotarium arena (3.2 m x 2 m)
with random headings, tasks are go-to-goal CBFs with uniform goals, inputs
are limited to the reference code's u_max (0.2 m/s), specializations are random
with some zeros, and the desired distribution is uniform. The adversarial
instances (arbitrary rows, scales and parameters) and the switching variant
serve the exactness tests.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from mrta.allocator.problem import Needs, Params, Problem
from mrta.allocator.rows import Gamma, team_rows
from mrta.allocator.tasks import Task, TaskSet
from mrta.sim.kinds import Unicycle
from mrta.sim.robotarium import ARENA_X_MAX, ARENA_X_MIN, ARENA_Y_MAX, ARENA_Y_MIN, OUTPUT_SPEED_MAX

ARENA_LOW = np.array([ARENA_X_MIN, ARENA_Y_MIN])
ARENA_HIGH = np.array([ARENA_X_MAX, ARENA_Y_MAX])
BENCH_GAMMA = Gamma("linear", 0.08)
BENCH_PARAMS = Params(C=1e3, l=1e-3, kappa=1e4, delta_max=10.0)  # the scenarios' values


def random_team(rng: np.random.Generator, n_robots: int, n_tasks: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(states (N, 3), goals (M, 2), s (N, M)) for a random paper-like team."""
    pos = rng.uniform(ARENA_LOW, ARENA_HIGH, size=(n_robots, 2))
    theta = rng.uniform(-np.pi, np.pi, size=(n_robots, 1))
    goals = rng.uniform(ARENA_LOW, ARENA_HIGH, size=(n_tasks, 2))
    s = rng.uniform(0.0, 1.0, size=(n_robots, n_tasks))
    s[rng.uniform(size=s.shape) < 0.2] = 0.0
    return np.hstack([pos, theta]), goals, s


def team_problem(
    states: np.ndarray,
    tasks: TaskSet | Sequence[Task] | np.ndarray,
    s: np.ndarray,
    gamma: Gamma = BENCH_GAMMA,
    params: Params = BENCH_PARAMS,
    u_max: float = OUTPUT_SPEED_MAX,
    t: float | None = None,
) -> Problem:
    """The MIQP of unicycles at `states` (N, 3) for `tasks` (any kinds, or go-to-goal goals (M, 2)) at time t."""
    model = Unicycle()
    N, M = len(states), len(tasks)
    Lg, r = team_rows([model] * N, list(states), tasks, gamma, t=t)
    return Problem.build(Lg, r, s, np.full((N, 2), u_max), np.full(M, 1.0 / M), params=params)


def random_problem(rng: np.random.Generator, n_robots: int, n_tasks: int, **kw: Any) -> Problem:
    return team_problem(*random_team(rng, n_robots, n_tasks), **kw)


def adversarial_problem(rng: np.random.Generator, N: int, M: int) -> Problem:
    """Adversarial random instances: arbitrary row directions, signs and scales, zeros in s."""
    Lg = rng.normal(size=(N, M, 2)) * rng.choice([0.1, 1.0, 5.0])
    r = rng.normal(size=(N, M)) * rng.choice([0.01, 0.1, 1.0])
    s = rng.uniform(size=(N, M))
    s[rng.uniform(size=(N, M)) < 0.25] = 0.0
    u_max = rng.uniform(0.05, 0.3, size=(N, 2))
    pi_star = rng.dirichlet(np.ones(M))
    T = rng.uniform(0.0, 2.0, size=M)
    params = Params(
        C=float(rng.choice([1.0, 1e3])),
        l=float(rng.choice([1e-3, 1.0])),
        kappa=float(rng.choice([10.0, 1e3])),
        delta_max=float(rng.choice([1.0, 10.0, 1e3])),
    )
    return Problem.build(Lg, r, s, u_max, pi_star, T, params)


def with_switching(rng: np.random.Generator, problem: Problem, switch_cost: float | None = None) -> Problem:
    """The same instance with a switch cost (drawn from a range that matters) and random previous tasks."""
    sc = float(rng.choice([1e-4, 0.01, 0.3, 5.0])) if switch_cost is None else switch_cost
    p = problem.params
    params = Params(C=p.C, l=p.l, kappa=p.kappa, delta_max=p.delta_max, switch_cost=sc)
    prev = rng.integers(-1, problem.n_tasks, size=problem.n_robots)
    return Problem.build(
        problem.Lg, problem.r, problem.s, problem.u_max, problem.pi_star, problem.T, params, prev_top=prev
    )


def random_needs(rng: np.random.Generator, n_robots: int, n_tasks: int, idle: bool | None = None) -> Needs:
    """Random head counts, capabilities (0, 1 or 2 of one or two features) and requirements (on some tasks),
    and idling (drawn unless given): mostly meetable, some not (the search must say so)."""
    N, M = n_robots, n_tasks
    K = int(rng.integers(1, 3))
    cap = rng.choice([0.0, 1.0, 2.0], size=(N, K), p=[0.3, 0.5, 0.2])
    req = np.where(rng.uniform(size=(M, K)) < 0.3, rng.choice([1.0, 2.0, 3.0], size=(M, K), p=[0.5, 0.4, 0.1]), 0.0)
    n_min = np.where(rng.uniform(size=M) < 0.4, rng.integers(0, 3, size=M), 0)
    n_max = np.where(rng.uniform(size=M) < 0.4, n_min + rng.integers(1, 3, size=M), N)
    allow = bool(rng.uniform() < 0.5) if idle is None else idle
    return Needs.build(N, M, n_min, n_max, cap, req, allow_idle=allow)


def with_needs(rng: np.random.Generator, problem: Problem, idle: bool | None = None) -> Problem:
    """The same instance with random needs (`random_needs`); s is zeroed where a capability is lacking."""
    p = problem
    needs = random_needs(rng, p.n_robots, p.n_tasks, idle)
    return Problem.build(p.Lg, p.r, p.s, p.u_max, p.pi_star, p.T, p.params, prev_top=p.prev_top, needs=needs)


# Per-axis output-velocity limits of the two kinds the wide family mixes (m/s): a quadcopter's and a
# unicycle's whose second axis is fast (the issue-21 families).
QUADCOPTER_LIMITS = (0.3, 0.3)
UNICYCLE_LIMITS = (0.2, 3.6)


def _log_uniform(rng: np.random.Generator, low: float, high: float) -> float:
    return float(np.exp(rng.uniform(np.log(low), np.log(high))))


def wide_problem(rng: np.random.Generator, N: int, M: int) -> Problem:
    """Wide-range instances: parameters spread over decades, sparse and badly scaled (issue 21).

    C in [1, 1e6], l in [1e-6, 1], kappa in [1.6, 1e3], delta_max in [1e-1, 1e6] (log-uniform); go-to-goal
    rows in the arena with a random gain and a robust term (a disturbance box of up to 0.1 m/s per axis:
    r += d . |Lg|); ~35% of the specializations zero and one task no robot may do (its column all zero);
    quadcopter and unicycle limits mixed.
    """
    pos = rng.uniform(ARENA_LOW, ARENA_HIGH, size=(N, 2))
    goals = rng.uniform(ARENA_LOW, ARENA_HIGH, size=(M, 2))
    diff = pos[:, None, :] - goals[None, :, :]
    Lg = -2.0 * diff  # grad_p of h = -||p - goal||^2
    gain = _log_uniform(rng, 0.01, 3.0)
    d = rng.uniform(0.0, 0.1, size=(N, 1, 2))
    r = gain * np.sum(diff**2, axis=2) + np.sum(np.abs(Lg) * d, axis=2)
    s = rng.uniform(size=(N, M))
    s[rng.uniform(size=(N, M)) < 0.35] = 0.0
    if M > 1:
        s[:, rng.integers(M)] = 0.0
    kinds = rng.integers(2, size=N)
    u_max = np.where(kinds[:, None] == 0, QUADCOPTER_LIMITS, UNICYCLE_LIMITS)
    pi_star = rng.dirichlet(np.ones(M))
    T = rng.uniform(0.1, 2.0, size=M)
    params = Params(
        C=_log_uniform(rng, 1.0, 1e6),
        l=_log_uniform(rng, 1e-6, 1.0),
        kappa=_log_uniform(rng, 1.6, 1e3),
        delta_max=_log_uniform(rng, 0.1, 1e6),
    )
    return Problem.build(Lg, r, s, u_max, pi_star, T, params)


def random_charge_terms(rng: np.random.Generator, problem: Problem) -> tuple[np.ndarray, np.ndarray]:
    """Random batteries' terms (docs/method.md sec. 13) for `problem`: (barrier (N, 3), allowed (N, M)).

    Half the draws as a team's batteries make them (`team_batteries`: random charges and reserves, robots at
    random points, the last task a station's charge task, some robots charging); the others arbitrary: hard rows
    in any direction with rb from far inside the box to 0.999 of its reach, and random disallowed top tasks."""
    from mrta.allocator.battery import team_batteries
    from mrta.sim.battery import Battery, Station

    N, M = problem.n_robots, problem.n_tasks
    if M > 1 and rng.uniform() < 0.5:  # (one task, the station, would leave robots without a battery nothing)
        q = rng.uniform(ARENA_LOW, ARENA_HIGH)
        station = Station(float(q[0]), float(q[1]), 0.08)
        batteries: list[Battery | None] = []
        for _ in range(N):
            cap = float(rng.uniform(10.0, 100.0))
            res, leave = rng.uniform(0.0, 0.3) * cap, rng.uniform(0.5, 1.0) * cap
            b = Battery(cap, cap, float(rng.uniform(0.0, 2.0)), float(rng.uniform(0.0, 10.0)), 5.0, res, leave)
            batteries.append(b if rng.uniform() < 0.7 else None)
        charges = [None if b is None else float(rng.uniform(0.0, b.capacity)) for b in batteries]
        points = rng.uniform(ARENA_LOW, ARENA_HIGH, size=(N, 2))
        held = rng.integers(-1, M, size=N).tolist()
        charging = [0 if rng.uniform() < 0.2 else -1 for _ in range(N)]
        terms = team_batteries(
            batteries, charges, points, problem.u_max.tolist(), [M - 1], [station], M, held, charging
        )
        return terms.barrier, terms.allowed
    Lb = rng.normal(size=(N, 2)) * rng.choice([0.1, 1.0, 10.0])
    reach = np.sum(np.abs(Lb) * problem.u_max, axis=1)
    rb = reach * rng.choice([-2.0, -0.5, 0.0, 0.5, 0.9, 0.999], size=N)
    rb[rng.uniform(size=N) < 0.3] = -np.inf
    allowed = rng.uniform(size=(N, M)) > 0.15
    allowed[np.arange(N), rng.integers(M, size=N)] = True  # a robot allowed nothing: only on some draws
    allowed[rng.uniform(size=N) < 0.05] = False
    return np.column_stack([Lb, rb]), allowed


def with_charges(rng: np.random.Generator, problem: Problem) -> Problem:
    """The same instance with random batteries' terms (`random_charge_terms`)."""
    p = problem
    barrier, allowed = random_charge_terms(rng, p)
    return Problem.build(
        p.Lg, p.r, p.s, p.u_max, p.pi_star, p.T, p.params, p.prev_top, p.needs, barrier=barrier, allowed=allowed
    )
