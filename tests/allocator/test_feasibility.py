"""Infeasibility proofs (mrta.allocator.feasibility): found for infeasible pairs, never passed for feasible ones."""

from __future__ import annotations

import numpy as np
from hypothesis import given, seed, settings
from hypothesis import strategies as st

from mrta.allocator.feasibility import farkas_holds, half_planes, infeasibility_certificate
from mrta.allocator.random_instances import wide_problem


def _lp_feasible_point(Lg, b, u_max, rng, tries=20000):
    """Some u in the box meeting every row, by sampling (an independent witness), or None."""
    u = rng.uniform(-u_max, u_max, size=(tries, 2))
    ok = np.all(u @ Lg.T >= b, axis=1)
    return u[np.argmax(ok)] if ok.any() else None


@seed(7)
@settings(max_examples=40, deadline=None)
@given(st.integers(0, 2**32 - 1), st.integers(1, 6))
def test_a_certificate_is_found_for_infeasible_pairs_and_holds(s, M):
    rng = np.random.default_rng(s)
    p = wide_problem(rng, 3, M)
    for i in range(3):
        for m in range(M):
            b = half_planes(p.r[i], m, p.params)
            y = infeasibility_certificate(p.Lg[i], p.r[i], p.u_max[i], m, p.params)
            witness = _lp_feasible_point(p.Lg[i], b, p.u_max[i], rng)
            if witness is not None:
                assert y is None  # a feasible pair is never proven infeasible
            if y is not None:
                assert farkas_holds(p.Lg[i], b, p.u_max[i], y)
            reach = np.abs(p.Lg[i]) @ p.u_max[i]
            if np.any(reach < b - 1e-6 * (1.0 + np.abs(b))):  # one row alone is out of reach
                assert y is not None


@seed(8)
@settings(max_examples=60, deadline=None)
@given(st.integers(0, 2**32 - 1))
def test_a_forged_certificate_never_passes_on_a_feasible_pair(s):
    """Attack: any multipliers at all, on rows that a known u meets: the check must refuse them."""
    rng = np.random.default_rng(s)
    M = int(rng.integers(1, 8))
    Lg = rng.normal(size=(M, 2)) * 10.0 ** rng.uniform(-3, 3)
    u_max = rng.uniform(0.05, 4.0, size=2)
    u = rng.uniform(-u_max, u_max)
    b = Lg @ u - rng.exponential(size=M) * 10.0 ** rng.uniform(-12, 0)  # met at u, some rows nearly tight
    y = rng.exponential(size=M) * (rng.uniform(size=M) < 0.7)
    assert not farkas_holds(Lg, b, u_max, y)
    assert not farkas_holds(Lg, b, u_max, -np.abs(y) - 1.0)  # negative multipliers are no proof
