"""Paper-like random MIQP instances (used by the tests and `mrta bench solver`).

Robots are unicycles placed uniformly in the Robotarium arena (3.2 m x 2 m)
with random headings, tasks are go-to-goal CBFs with uniform goals, inputs
are limited to 0.2 (the reference code's u_max), specializations are random
with some zeros, and the desired distribution is uniform.
"""
from __future__ import annotations

import numpy as np

from allocator.problem import Params, Problem
from allocator.rows import Gamma, team_rows
from sim.robots import Unicycle

ARENA_LOW = np.array([-1.6, -1.0])
ARENA_HIGH = np.array([1.6, 1.0])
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


def team_problem(states: np.ndarray, goals: np.ndarray, s: np.ndarray,
                 gamma: Gamma = BENCH_GAMMA, params: Params = BENCH_PARAMS,
                 u_max: float = 0.2) -> Problem:
    model = Unicycle()
    N, M = len(states), len(goals)
    Lg, r = team_rows([model] * N, list(states), goals, gamma)
    return Problem.build(Lg, r, s, np.full((N, 2), u_max), np.full(M, 1.0 / M), params=params)


def random_problem(rng: np.random.Generator, n_robots: int, n_tasks: int, **kw) -> Problem:
    return team_problem(*random_team(rng, n_robots, n_tasks), **kw)
