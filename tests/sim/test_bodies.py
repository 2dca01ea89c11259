"""Issue 25 from the attacker's side: a hostile allocator drives robots at each other and into the walls, in
lock-step (mrta.bench.bodies: every robot's own filter, optionally after the team filter); the robots' bodies stay
apart and inside the arena. Measured here from the states alone (a state's x, y is the body's centre for both
kinds, GRITSbot radius 0.055 m), not by the code under test."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mrta.bench.bodies import cases, run_attack
from mrta.sim.kinds import SingleIntegrator, Unicycle
from mrta.sim.safety import create_safety_filter

RADIUS = 0.055  # m, the GRITSbot's
MARGIN = 0.01  # m between two bodies, and between a body and a wall (docs/safety.md sec. 1)
X, Y = 1.6, 1.0  # the arena's half sizes


def least_clearances(trajectory) -> tuple:
    """(least centre distance less the two radii over the run, least distance from a body's edge to a wall)."""
    pair, wall = math.inf, math.inf
    for xs in trajectory:
        c = np.array([x[:2] for x in xs], dtype=float)
        wall = min(wall, float(np.min(np.minimum(X - np.abs(c[:, 0]), Y - np.abs(c[:, 1])))) - RADIUS)
        for i in range(len(c)):
            for j in range(i + 1, len(c)):
                pair = min(pair, float(np.hypot(*(c[i] - c[j]))) - 2 * RADIUS)
    return pair, wall


@pytest.mark.parametrize("team", [False, True], ids=["robot filters alone", "team filter first"])
@pytest.mark.parametrize("name", list(cases()))
def test_a_hostile_allocator_never_brings_two_bodies_within_the_margin(name, team):
    models, states, targets = cases()[name]
    trajectory = run_attack(models, states, targets, create_safety_filter() if team else None)
    pair, wall = least_clearances(trajectory)
    print(f"\n{name}: closest centres {pair + 2 * RADIUS:.4f} m, body to wall {wall:.4f} m")
    assert pair >= MARGIN - 1e-9 and wall >= MARGIN - 1e-9
    moved = max(math.dist(a[:2], b[:2]) for a, b in zip(trajectory[0], trajectory[-1]))
    assert moved > 0.02  # the robots obeyed the attacker (those by the walls had 5 cm to go)


@settings(max_examples=12, deadline=None)
@given(st.integers(0, 2**32 - 1), st.integers(2, 4))
def test_random_hostile_attacks_keep_the_bodies_apart(seed, n):
    """Robots of both kinds placed at random (bodies clear of each other and of the walls), every one driven at
    a random other robot's centre (or at the group's middle) with the bench's styles."""
    rng = np.random.default_rng(seed)
    models, states = [], []
    while len(states) < n:
        m = Unicycle() if rng.random() < 0.6 else SingleIntegrator()
        c = rng.uniform([-0.8, -0.5], [0.8, 0.5])
        if all(math.dist(c, s[:2]) >= 0.3 for s in states):
            models.append(m), states.append(m.pose_state(c[0], c[1], rng.uniform(-np.pi, np.pi)))
    targets = [int((i + 1 + rng.integers(0, n - 1)) % n) if rng.random() < 0.7 else (0.0, 0.0) for i in range(n)]
    targets = [t if t != i else (i + 1) % n for i, t in enumerate(targets)]
    pair, wall = least_clearances(run_attack(models, states, targets, steps=360))
    assert pair >= MARGIN - 1e-9 and wall >= MARGIN - 1e-9
