"""The assignment improved from a start (cycle cancelling) against scipy's slot-matrix assignment."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mrta.allocator.assignment import assign_lsap, slot_increments
from mrta.allocator.reassign import assign_from, reassign


def _instance(rng, N, M, ties=False):
    costs = rng.uniform(0.0, 2.0, size=(N, M)) * float(rng.choice([1e-3, 1.0, 1e4]))
    if ties:
        costs = np.round(costs, 1)
    costs[rng.uniform(size=(N, M)) < 0.2] = np.inf
    costs[np.arange(N), rng.integers(M, size=N)] = rng.uniform(0.0, 2.0, size=N)  # one finite option each
    eligible = rng.uniform(size=(N, M)) < 0.75
    pi, T, C = rng.dirichlet(np.ones(M)), rng.uniform(0.0, 2.0, size=M), float(rng.choice([1.0, 1e3, 1e5]))
    return costs, eligible, slot_increments(pi, T, C, N)


def _own_value(costs, eligible, increments, top):
    N, M = costs.shape
    counts = np.bincount(top[eligible[np.arange(N), top]], minlength=M)
    return costs[np.arange(N), top].sum() + sum(increments[m, : counts[m]].sum() for m in range(M))


@settings(max_examples=300, deadline=None)
@given(N=st.integers(1, 14), M=st.integers(1, 6), seed=st.integers(0, 2**32 - 1), ties=st.booleans())
def test_from_any_feasible_start_the_optimum_of_the_slot_matrix(N, M, seed, ties):
    rng = np.random.default_rng(seed)
    costs, eligible, increments = _instance(rng, N, M, ties)
    start = np.array([rng.choice(np.flatnonzero(np.isfinite(costs[i]))) for i in range(N)])
    found = reassign(costs, eligible, increments, start)
    assert found is not None
    top, value = found
    ref_top, ref_value = assign_lsap(costs, eligible, increments)
    assert value == pytest.approx(ref_value, rel=1e-9, abs=1e-9 * np.max(np.abs(increments), initial=1.0))
    assert np.isfinite(costs[np.arange(N), top]).all()
    assert _own_value(costs, eligible, increments, top) == pytest.approx(value, rel=1e-12, abs=1e-12)
    # a robot outside the slots is on its cheapest task it does not count for
    free = ~eligible[np.arange(N), top]
    assert np.all(costs[free, top[free]] == np.min(np.where(eligible[free], np.inf, costs[free]), axis=1))


def test_an_optimal_start_is_kept_on_ties():
    costs = np.ones((4, 2))
    eligible = np.ones((4, 2), dtype=bool)
    increments = slot_increments(np.array([0.5, 0.5]), np.ones(2), 1e3, 4)
    for start in ([0, 0, 1, 1], [1, 0, 1, 0], [0, 1, 1, 0]):
        top, _ = reassign(costs, eligible, increments, np.array(start))
        assert top.tolist() == start


def test_a_start_it_cannot_use_is_refused_and_assign_from_solves_from_empty():
    rng = np.random.default_rng(3)
    costs, eligible, increments = _instance(rng, 8, 4)
    costs[0, 0] = np.inf
    start = np.zeros(8, dtype=int)
    assert reassign(costs, eligible, increments, start) is None  # a start pair of infinite cost
    assert reassign(costs, eligible, increments, start[:5]) is None  # the wrong length
    top, value = assign_from(costs, eligible, increments, start)
    assert value == pytest.approx(assign_lsap(costs, eligible, increments)[1], rel=1e-12)
    # no cycle allowed: an optimal start is returned, and nothing but the optimum ever is
    ok = np.array([int(np.flatnonzero(np.isfinite(c))[0]) for c in costs])
    once = reassign(costs, eligible, increments, ok, max_cycles=0)
    optimum = assign_lsap(costs, eligible, increments)[1]
    own = _own_value(costs, eligible, increments, ok)
    if own <= optimum + 1e-9 * abs(optimum):
        assert once is not None
    if once is not None:
        assert once[1] == pytest.approx(optimum, rel=1e-12)
