"""PIQP's answer to a jam's filter QP made exact (mrta.sim.active_polish), against Clarabel (an interior-point
solver that shares no code with the filter or PIQP) on seeded jams: robots packed tighter than the safety
radius, head-on pairs, repeated, scaled and zero rows (dependent active rows: no Cholesky factor)."""

from __future__ import annotations

import clarabel
import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from scipy import sparse as sp

from mrta.sim.active_polish import polish_by_duals
from mrta.sim.filter_rows import FEASIBLE
from mrta.sim.safety_qp import _Rows, _solve_duals, _solve_lazy


def clarabel_projection(w_nom: np.ndarray, rows: _Rows) -> tuple[str, np.ndarray, np.ndarray]:
    """min ||w - w_nom||^2 s.t. G w <= h by Clarabel at 1e-10: (status, w (n, 2), the rows' multipliers)."""
    n = len(w_nom)
    s = clarabel.DefaultSettings()
    s.verbose = False
    s.tol_gap_abs = s.tol_gap_rel = s.tol_feas = 1e-10
    P = sp.csc_matrix(2.0 * sp.identity(2 * n))
    cones = [clarabel.NonnegativeConeT(len(rows))]
    sol = clarabel.DefaultSolver(P, -2.0 * w_nom.ravel(), sp.csc_matrix(rows.dense(n)), rows.h.copy(), cones, s).solve()
    return str(sol.status), np.array(sol.x).reshape(n, 2), np.array(sol.z)


def jam_rows(rng: np.random.Generator, n: int, spacing: float) -> tuple[np.ndarray, _Rows]:
    """n robots on a jittered lattice `spacing` apart (below the 0.2 m radius: packed), half of them driven
    head-on at the centre; a pair row per pair within 2.5 spacings (negative inside the radius: an escape
    speed, no more than a random point w_f meets), a box of four rows per robot, and repeated, scaled and zero
    rows."""
    side = int(np.ceil(np.sqrt(n)))
    p = np.array([(k % side, k // side) for k in range(n)], dtype=float) * spacing
    p += rng.uniform(-0.2, 0.2, (n, 2)) * spacing
    w_nom = rng.normal(size=(n, 2)) * 0.1
    w_nom[: n // 2] = -0.1 * (p[: n // 2] - p[: n // 2].mean(axis=0))
    i, j = np.triu_indices(n, 1)
    e = p[i] - p[j]
    dist = np.linalg.norm(e, axis=1)
    near = dist < 2.5 * spacing
    i, j, e, dist = i[near], j[near], e[near], dist[near]
    ga = -e / np.maximum(dist, 1e-9)[:, None]
    w_f = rng.normal(size=(n, 2)) * 0.03  # a point every row holds: the jam has an answer
    h = np.maximum(np.clip(2.0 * (dist - 0.2), -0.05, 1.0), np.einsum("rd,rd->r", ga, w_f[i] - w_f[j]))
    pairs = _Rows(i, ga, j, -ga, h)
    lim = np.repeat(np.maximum(rng.uniform(0.1, 0.3, n), np.abs(w_f).max(axis=1)), 4)
    eye = np.tile([[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, -1.0]], (n, 1))
    box = _Rows(np.repeat(np.arange(n), 4), eye, np.repeat(np.arange(n), 4), np.zeros((4 * n, 2)), lim)
    dup = rng.integers(0, len(pairs), max(1, len(pairs) // 6))
    scale = rng.choice([1.0, 4.0, 1e-3], len(dup))[:, None]
    extra = _Rows(pairs.a[dup], pairs.ga[dup] * scale, pairs.b[dup], pairs.gb[dup] * scale, pairs.h[dup] * scale[:, 0])
    zero = _Rows(np.zeros(2, np.int64), np.zeros((2, 2)), np.ones(2, np.int64), np.zeros((2, 2)), np.array([0.0, 1.0]))
    return w_nom, _Rows.concat([pairs, extra, box, zero])


def assert_optimum(w_nom: np.ndarray, rows: _Rows, w: np.ndarray) -> None:
    """w holds every row, is as near Clarabel's answer as the reference's accuracy on degenerate rows allows
    (~1e-6), and is no costlier than it beyond what a KKT point within FEASIBLE may be: each active row within
    FEASIBLE of equality costs up to its multiplier times that; the reference saves its multipliers times
    what it exceeds rows by."""
    status, ref, z = clarabel_projection(w_nom, rows)
    assert status == "Solved"
    assert np.all(rows.lhs(w) <= rows.h + FEASIBLE)
    np.testing.assert_allclose(w, ref, rtol=0, atol=1e-5)
    saved = float(np.abs(z) @ np.maximum(rows.lhs(ref) - rows.h, 0.0))
    slack = FEASIBLE * float(np.abs(z).sum())
    assert np.sum((w - w_nom) ** 2) <= np.sum((ref - w_nom) ** 2) + saved + slack + 1e-12


def piqp_duals(w_nom: np.ndarray, rows: _Rows) -> tuple[np.ndarray, np.ndarray] | None:
    """PIQP's answer and multipliers, or None where the jam has no answer (escape speeds beyond the boxes)."""
    n = len(w_nom)
    status, x, z = _solve_duals(w_nom.ravel(), rows.csc(n), rows.h, 1e-9, True)
    return (x.reshape(n, 2), z) if status.name == "PIQP_SOLVED" else None


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(24, 300), spacing=st.floats(0.12, 0.3))
def test_a_jam_polished_is_clarabels_optimum(seed, n, spacing):
    """Packed, head-on, degenerate rows: where the polish answers, it is the optimum, every row held (the
    share it answers is test_a_large_jam_is_certified_and_exact's)."""
    rng = np.random.default_rng(seed)
    w_nom, rows = jam_rows(rng, n, spacing)
    solved = piqp_duals(w_nom, rows)
    assume(solved is not None)
    w = polish_by_duals(w_nom, rows, solved[1])
    if w is not None:
        assert_optimum(w_nom, rows, w)


@pytest.mark.parametrize("seed", range(4))
def test_a_large_jam_is_certified_and_exact(seed):
    """1000 robots packed 0.15 m apart (more active rows than independent directions): certified, optimal."""
    rng = np.random.default_rng(40 + seed)
    w_nom, rows = jam_rows(rng, 1000 if seed == 0 else 400, 0.15)
    solved = piqp_duals(w_nom, rows)
    assert solved is not None
    x, z = solved
    w = polish_by_duals(w_nom, rows, z)
    assert w is not None
    assert_optimum(w_nom, rows, w)
    assert np.sum((w - w_nom) ** 2) <= np.sum((x - w_nom) ** 2) + 1e-12  # no costlier than PIQP's


@pytest.mark.parametrize("seed", range(6))
def test_wrong_multipliers_give_no_answer_or_the_optimum(seed):
    """Random multipliers (a wrong active set, rows at 0 left out): never a wrong answer called exact."""
    rng = np.random.default_rng(90 + seed)
    w_nom, rows = jam_rows(rng, 60, 0.15)
    solved = piqp_duals(w_nom, rows)
    assert solved is not None
    z = solved[1]
    z_bad = [rng.exponential(0.1, len(z)), z * (rng.random(len(z)) < 0.7), z[rng.permutation(len(z))]]
    for zb in z_bad:
        w = polish_by_duals(w_nom, rows, zb)
        if w is not None:
            assert_optimum(w_nom, rows, w)
    for zb in (np.full(len(z), np.nan), z[:-1]):
        assert polish_by_duals(w_nom, rows, zb) is None


def test_rows_no_w_meets_are_not_certified():
    """w_0x <= -1 and -w_0x <= -1 both 'active': no KKT point, so None (PIQP's answer, labelled, stands)."""
    e = np.array([[1.0, 0.0], [-1.0, 0.0]])
    rows = _Rows(np.zeros(2, np.int64), e, np.zeros(2, np.int64), np.zeros((2, 2)), np.array([-1.0, -1.0]))
    assert polish_by_duals(np.zeros((1, 2)), rows, np.array([1.0, 1.0])) is None


@pytest.mark.parametrize("seed", range(2))
def test_a_jams_lazy_clusters_are_labelled_exact(seed):
    """One 300-robot cluster (over the projection's cap): PIQP's QP, polished, labelled exact, the optimum."""
    rng = np.random.default_rng(20 + seed)
    w_nom, rows = jam_rows(rng, 300, 0.15)
    statuses, w, largest, exact = _solve_lazy(w_nom, rows, len(w_nom), 1e-9, True, True)
    assert statuses and largest > 64 and w is not None
    assert exact
    assert_optimum(w_nom, rows, w)
