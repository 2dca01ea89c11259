"""Pair multipliers carried across steps (mrta.allocator.pair_batch): valid bounds whatever the cache, the
same optimum with a cache as without one."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from mrta.allocator.miqp import solve
from mrta.allocator.pair_batch import PairCache
from mrta.allocator.pair_costs import PairCosts
from mrta.allocator.random_instances import adversarial_problem, random_team, team_problem, wide_problem
from tests.allocator.qp_reference import pair_cost

FAMILIES = {"paper": lambda rng, N, M: team_problem(*random_team(rng, N, M)), "adv": adversarial_problem}
FAMILIES["wide"] = wide_problem


def _cache_of(problem) -> PairCache:
    cache = PairCache()
    PairCosts(problem).remember(cache)
    return cache


def _reference(problem, i, m) -> float:
    p, pr = problem, problem.params
    return pair_cost(p.Lg[i], p.r[i], p.s[i], p.u_max[i], m, pr.l, pr.kappa, pr.delta_max)


@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(family=st.sampled_from(sorted(FAMILIES)), seed=st.integers(0, 2**32 - 1), shuffle=st.booleans())
@example(family="adv", seed=12527942, shuffle=False)  # a pair value near 1e-7 the reference once failed to solve
def test_bounds_from_another_instances_multipliers_never_exceed_the_pair_costs(family, seed, shuffle):
    """Any multipliers give a lower bound: those of another instance, its robots shuffled or not."""
    rng = np.random.default_rng(seed)
    N, M = int(rng.integers(1, 6)), int(rng.integers(1, 5))
    old, new = FAMILIES[family](rng, N, M), FAMILIES[family](rng, N, M)
    cache = _cache_of(old)
    if shuffle:
        order = rng.permutation(N)
        cache.lam, cache.mu, cache.have = cache.lam[order], cache.mu[order] * 3.0, cache.have[order]
    bounds = cache.bounds(new)
    for i in range(N):
        for m in range(M):
            truth = _reference(new, i, m)
            assert not bounds[i, m] > truth + 1e-7 * max(1.0, abs(truth)), (i, m, bounds[i, m], truth)


@pytest.mark.parametrize("family", sorted(FAMILIES))
def test_bounds_from_the_instances_own_optima_are_close_to_the_costs(family):
    rng = np.random.default_rng(4)
    gaps = []
    for _ in range(10):
        problem = FAMILIES[family](rng, 6, 4)
        costs = PairCosts(problem)
        bounds = _cache_of(problem).bounds(problem)
        solved = np.isfinite(costs.exact) & ~costs.screened
        exact = costs.exact[solved]
        assert np.all(bounds[solved] <= exact + 1e-9 * np.maximum(1.0, np.abs(exact)))
        gaps += list((exact - bounds[solved]) / np.maximum(1e-3, np.abs(exact)))
    # multipliers rebuilt from an optimum bound it closely: most within 1e-4 relative (kinks split roughly)
    assert np.median(gaps) < 1e-4, np.percentile(gaps, [50, 90, 100])


@pytest.mark.parametrize("family", ["paper", "wide"])
def test_a_moving_team_solved_with_a_cache_has_the_optimum_without_one(family):
    rng = np.random.default_rng(7)
    cache, top = PairCache(), None
    base = FAMILIES[family](rng, 30, 5)
    for step in range(12):
        drift = 1.0 + 0.002 * step * np.sin(np.arange(base.r.size)).reshape(base.r.shape)
        problem = type(base).build(
            base.Lg * drift[..., None], base.r * drift, base.s, base.u_max, base.pi_star, base.T, base.params
        )
        ours = solve(problem, seed_top=top, cache=cache)
        plain = solve(problem)
        assert ours.status == plain.status
        if plain.status == "optimal":
            assert abs(ours.objective - plain.objective) <= 1e-6 * max(1.0, abs(plain.objective))
            top = ours.top
    assert cache.have.sum() > 0
