"""Paper-like random MIQP instances (used by the tests and `mrta bench solver`).

Robots are unicycles placed uniformly in the Robotarium arena (3.2 m x 2 m)
with random headings, tasks are go-to-goal CBFs with uniform goals, inputs
are limited to the reference code's u_max (0.2 m/s), specializations are random
with some zeros, and the desired distribution is uniform. The adversarial
instances (arbitrary rows, scales and parameters) and the switching variant
serve the exactness tests.
"""

from __future__ import annotations

import numpy as np

from mrta.allocator.problem import Params, Problem
from mrta.allocator.rows import Gamma, team_rows
from mrta.sim.kinds import Unicycle
from mrta.sim.robotarium import ARENA_X_MAX, ARENA_X_MIN, ARENA_Y_MAX, ARENA_Y_MIN, OUTPUT_SPEED_MAX

ARENA_LOW = np.array([ARENA_X_MIN, ARENA_Y_MIN])
ARENA_HIGH = np.array([ARENA_X_MAX, ARENA_Y_MAX])
BENCH_GAMMA = Gamma("linear", 0.08)
BENCH_PARAMS = Params(C=1e3, l=1e-3, kappa=1e4, delta_max=10.0)  # the scenarios' values


def random_team(rng: np.random.Generator, n_robots: int, n_tasks: int):
    """(states (N, 3), goals (M, 2), s (N, M)) for a random paper-like team."""
    pos = rng.uniform(ARENA_LOW, ARENA_HIGH, size=(n_robots, 2))
    theta = rng.uniform(-np.pi, np.pi, size=(n_robots, 1))
    goals = rng.uniform(ARENA_LOW, ARENA_HIGH, size=(n_tasks, 2))
    s = rng.uniform(0.0, 1.0, size=(n_robots, n_tasks))
    s[rng.uniform(size=s.shape) < 0.2] = 0.0
    return np.hstack([pos, theta]), goals, s


def team_problem(
    states: np.ndarray,
    tasks,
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


def random_problem(rng: np.random.Generator, n_robots: int, n_tasks: int, **kw) -> Problem:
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
