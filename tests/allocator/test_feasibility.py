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


def _highs_margin(Lg, b, u_max):
    """The largest e with Lg u >= b + e sigma for some u in the box (HiGHS, an independent LP): < 0 iff infeasible."""
    from scipy.optimize import linprog

    sigma = 1.0 + np.abs(Lg) @ u_max + np.abs(b)
    res = linprog(
        [0.0, 0.0, -1.0],
        A_ub=np.hstack([-Lg, sigma[:, None]]),
        b_ub=-b,
        bounds=[(-u_max[0], u_max[0]), (-u_max[1], u_max[1]), (None, 1.0)],
        method="highs",
    )
    assert res.status == 0
    return -res.fun


@st.composite
def _cut_boxes(draw):
    """Rows through points near the box, at scales over decades: infeasible by one, two or three rows together."""
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    M = draw(st.integers(1, 9))
    u_max = rng.uniform(0.05, 4.0, size=2)
    angle = rng.uniform(0, 2 * np.pi, size=M)
    Lg = np.stack([np.cos(angle), np.sin(angle)], axis=1) * 10.0 ** rng.uniform(-3, 3, size=(M, 1))
    Lg[rng.uniform(size=(M, 2)) < 0.15] = 0.0  # rows along an axis, or empty
    through = rng.uniform(-1.5, 1.5, size=(M, 2)) * u_max
    b = np.sum(Lg * through, axis=1) + rng.normal(size=M) * 10.0 ** rng.uniform(-4, 0)
    return Lg, b, u_max


@seed(9)
@settings(max_examples=300, deadline=None)
@given(_cut_boxes())
def test_the_closed_form_certificate_decides_like_an_independent_lp(case):
    """pair_farkas against HiGHS: a proof exactly where the LP finds the rows infeasible by a clear margin, and
    none where it finds them feasible; every proof passes the margin check."""
    from mrta.allocator.pair_farkas import MARGIN_REL, best_certificate

    Lg, b, u_max = case
    y = np.empty(b.size)
    best = best_certificate(Lg, b, u_max, np.empty(b.size, dtype=np.int64), y)
    e = _highs_margin(Lg, b, u_max)
    if e < -1e-7:
        assert best > MARGIN_REL and farkas_holds(Lg, b, u_max, y)
    if e > 1e-7:
        assert best < 0 and not farkas_holds(Lg, b, u_max, y)
    assert (best > MARGIN_REL) == farkas_holds(Lg, b, u_max, y) or abs(best - MARGIN_REL) < 1e-12


@seed(10)
@settings(max_examples=40, deadline=None)
@given(st.integers(0, 2**32 - 1), st.integers(2, 8))
def test_the_native_engine_calls_a_pair_infeasible_only_with_a_proof(s, M):
    """solve_pairs' infeasible flags against HiGHS on the pair's half-planes (`half_planes`), wide family."""
    from mrta.allocator.pair_qp import solve_pairs

    rng = np.random.default_rng(s)
    p = wide_problem(rng, 6, M)
    rows, cols = np.divmod(np.arange(6 * M), M)
    batch = solve_pairs(p.Lg, p.r, p.s, p.u_max, cols, p.params, rows=rows)
    assert not np.any(batch.infeasible & batch.certified)
    for k in np.flatnonzero(~batch.certified):
        i, m = rows[k], cols[k]
        b = half_planes(p.r[i], m, p.params)
        e = _highs_margin(p.Lg[i], b, p.u_max[i])
        if batch.infeasible[k]:
            assert e < 0 and infeasibility_certificate(p.Lg[i], p.r[i], p.u_max[i], m, p.params) is not None
        elif e < -1e-7:
            raise AssertionError(f"pair {i}, {m}: infeasible by {e:.3g} yet not proven")


@seed(11)
@settings(max_examples=60, deadline=None)
@given(st.integers(0, 2**32 - 1))
def test_three_rows_infeasible_only_together_are_proven(s):
    """Rows at 120 degrees: any two meet in the box, the three never (their directions sum to 0) when they ask
    beta > 0; with beta < 0, u = 0 meets all. Only a three-row certificate decides it."""
    from mrta.allocator.pair_farkas import MARGIN_REL, best_certificate

    rng = np.random.default_rng(s)
    angle = rng.uniform(0, 2 * np.pi) + np.array([0.0, 2 * np.pi / 3, 4 * np.pi / 3])
    Lg = np.stack([np.cos(angle), np.sin(angle)], axis=1) * 10.0 ** rng.uniform(-3, 3, size=(3, 1))
    u_max = rng.uniform(0.05, 4.0, size=2)
    beta = rng.choice([-1.0, 1.0]) * 10.0 ** rng.uniform(-3, -1) * float(np.min(u_max))
    b = beta * np.linalg.norm(Lg, axis=1)
    noise = rng.normal(size=(4, 2)) * 10.0 ** rng.uniform(-2, 2, size=(4, 1))  # rows the box meets everywhere
    Lg = np.vstack([Lg, noise])
    b = np.concatenate([b, -np.abs(noise) @ u_max - 1.0])
    order = rng.permutation(7)
    Lg, b = Lg[order], b[order]
    y = np.empty(7)
    best = best_certificate(Lg, b, u_max, np.empty(7, dtype=np.int64), y)
    assert (best > MARGIN_REL) == (beta > 0)
    if beta > 0:
        assert farkas_holds(Lg, b, u_max, y) and np.count_nonzero(y) == 3
