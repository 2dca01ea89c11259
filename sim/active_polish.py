"""The filter QP's interior-point answers (PIQP's) made exact on the active sets they point to.

min ||w - w_nom||^2 s.t. G w <= h. `_polish_certified` guesses the active rows from the answer and solves
their equality QP by its Gram matrix (a small team's degenerate rows). In a large one (polish_by_duals) PIQP stops ~1e-6 m/s short of the optimum in a jam (1000 robots, ~1900
active rows), and there the active rows are dependent: more rows than the robots have directions for, so
their Gram matrix G_A G_A^T is singular and has no Cholesky factor. The method of multipliers on the
equalities G_A w = h_A does not need one: each step solves (I + SIGMA G_A^T G_A) w = w_nom - G_A^T y
+ SIGMA G_A^T h_A, whose matrix is positive definite whatever the rows, so it is factored once (sparse LU)
and reused; y starts at PIQP's multipliers and changes only within the rows' range, so it stays near them.
The answer w = w_nom - G_A^T y is a KKT point, hence the exact optimum, when y >= 0, every row holds within
FEASIBLE and every active row within FEASIBLE of equality; anything else returns None and PIQP's answer
stands (labelled inexact by the caller).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from mrta.sim.filter_rows import FEASIBLE

ACTIVE = 1e-6  # a row is active when PIQP's multiplier is above this share of the largest one
SIGMA = 1e4  # the penalty: larger converges in fewer steps but rounds the residuals up by as much
STEPS = 50  # multiplier steps at most (each one solve with the one factor)
CHOLESKY_FROM = 64  # active rows: a block of this many is polished sparse


def polish_by_duals(w_nom: np.ndarray, rows: Any, z: np.ndarray, rounds: int = 4) -> np.ndarray | None:
    """The exact optimum w (k, 2) of the filter QP over rows (mrta.sim.safety_qp._Rows) on the active set
    PIQP's multipliers z (R,) point to (module doc), or None where it is no KKT point. A row whose multiplier
    ends negative leaves the set, a violated one joins it, and the set is solved again, `rounds` times at most."""
    k = len(w_nom)
    w0 = np.asarray(w_nom, dtype=float).ravel()
    if z.shape != (len(rows),) or not np.all(np.isfinite(z)):
        return None
    G = rows.csc(k).tocsr()
    # a row's force z_r |g_r|, not z_r: a row scaled by 1e-3 has 1e3 times the multiplier
    force = z * np.sqrt(np.einsum("rd,rd->r", rows.ga, rows.ga) + np.einsum("rd,rd->r", rows.gb, rows.gb))
    act = np.flatnonzero(force > ACTIVE * max(1.0, float(force.max(initial=0.0))))
    for _ in range(rounds):
        y = _equality_multipliers(w0, G[act], rows.h[act], np.maximum(z[act], 0.0) / 2.0)  # w = w_nom - G^T z / 2
        if y is None:
            return None
        w = w0 - G[act].T @ y
        if y.min(initial=0.0) < 0.0:
            act = act[y >= 0.0]
            continue
        violated = np.flatnonzero(G @ w > rows.h + FEASIBLE)
        if len(violated):
            act = np.union1d(act, violated)
            continue
        out: np.ndarray = w.reshape(k, 2)
        return out if np.all(np.abs(G[act] @ w - rows.h[act]) <= FEASIBLE) else None
    return None


def _equality_multipliers(w0: np.ndarray, Ga: Any, ha: np.ndarray, y: np.ndarray) -> np.ndarray | None:
    """y of min 1/2 ||w - w0||^2 s.t. Ga w = ha (w = w0 - Ga^T y) by the method of multipliers from y (module
    doc); None where it does not converge to FEASIBLE / 10 or is not finite."""
    from scipy import sparse as sp
    from scipy.sparse.linalg import splu

    if len(ha) == 0:
        return y
    try:
        lu = splu((sp.identity(len(w0), format="csc") + SIGMA * (Ga.T @ Ga)).tocsc(), permc_spec="MMD_AT_PLUS_A")
    except RuntimeError:  # exactly singular: not for a positive definite matrix, but never trust it
        return None
    base, y = w0 + SIGMA * (Ga.T @ ha), y.copy()
    for _ in range(STEPS):
        r = Ga @ lu.solve(base - Ga.T @ y) - ha
        y += SIGMA * r
        if not np.abs(r).max() > 0.1 * FEASIBLE:
            return y if np.all(np.isfinite(y)) else None
    return None


def _polish(w: np.ndarray, w_nom: np.ndarray, rows: Any, tol: float = 1e-3, rounds: int = 3) -> np.ndarray:
    """_polish_certified's answer alone."""
    return _polish_certified(w, w_nom, rows, tol, rounds)[0]


def _polish_certified(
    w: np.ndarray, w_nom: np.ndarray, rows: Any, tol: float = 1e-3, rounds: int = 3
) -> tuple[np.ndarray, bool]:
    """Re-solve exactly on the active set the interior-point answer w (n, 2) points to: (w, whether exact).

    A saturated nominal command sits exactly on its limit with a zero
    multiplier; interior-point methods stop ~sqrt(gap) ~ 1e-5 short of such
    degenerate rows. Guess the active rows (generously), solve their equality QP
    in closed form, drop rows with negative multipliers and retry. An answer
    that is feasible with mu >= 0 satisfies the KKT conditions, so it is the
    exact optimum; if none is found PIQP's answer stands. The equality QP
    separates into blocks of active rows that share no robot: each block is
    solved (and polished or not) on its own, a small system instead of one of
    all active rows.
    """
    act = rows.lhs(w) >= rows.h - tol
    if not act.any():
        return w, False
    n = len(w)
    active = rows.take(act)
    label = _components(active.a, active.b, n)
    wp, solved = w_nom.copy(), True  # a robot in no active row: unconstrained, w = w_nom
    for c in np.unique(label[active.a]):
        robots = np.flatnonzero(label == c)
        block = active.take(label[active.a] == c)
        # more rows than unknowns: dependent, so a large block has no Cholesky (_psd_solve), skip building it
        hopeless = len(block) >= CHOLESKY_FROM and len(block) > 2 * len(robots)
        wb = None if hopeless else _polish_block(w_nom[robots].ravel(), block.local(robots, n), len(robots), rounds)
        wp[robots] = w[robots] if wb is None else wb.reshape(-1, 2)
        solved &= wb is not None
    return (wp, solved) if np.all(rows.lhs(wp) <= rows.h + 1e-10) else (w, False)


def _polish_block(w_nom: np.ndarray, block: Any, m: int, rounds: int) -> np.ndarray | None:
    """_polish on one block of active rows over its m robots: the KKT point (mu >= 0) of its equality QP, or None.
    A block of CHOLESKY_FROM rows or more is kept sparse (a jam of 1000 robots: ~1500 rows, each of <= 4
    non-zeros; a dense Gram matrix of them cost seconds)."""
    Ga = block.csc(m).tocsr() if len(block) >= CHOLESKY_FROM else block.dense(m)
    act = np.ones(len(block), dtype=bool)
    for _ in range(rounds):
        if not act.any():
            return w_nom.copy()
        Gb = Ga[np.flatnonzero(act)]
        # min ||w - w_nom||^2 s.t. Gb w = h_b  ->  w = w_nom - Gb^T mu / 2
        mu = _psd_solve(Gb @ Gb.T, Gb @ w_nom - block.h[act])
        if mu is None:
            return None
        mu *= 2.0
        if np.all(mu >= -1e-9):
            out: np.ndarray = w_nom - Gb.T @ mu / 2.0
            return out
        act[np.flatnonzero(act)[mu < -1e-9]] = False
    return None


def _psd_solve(M: Any, rhs: np.ndarray) -> np.ndarray | None:
    """A solution of M x = rhs (M = Gb Gb^T), or None. A small M by least squares (dependent active rows make
    it singular); a large one (sparse) by a sparse LU alone, None when it is singular or the solution does not
    solve it: there the rows are degenerate (a jammed crowd: more active rows than inputs, all with positive
    multipliers), the least-squares multipliers are then no KKT certificate anyway (they come out negative, or
    the point infeasible), and the decompositions cost many times the QP (team100: docs/performance.md sec. 4)."""
    if isinstance(M, np.ndarray):
        x: np.ndarray = np.linalg.lstsq(M, rhs, rcond=None)[0]
        return x
    from scipy.sparse.linalg import splu

    try:
        x = splu(M.tocsc(), permc_spec="MMD_AT_PLUS_A").solve(rhs)
    except RuntimeError:  # exactly singular
        return None
    if np.all(np.isfinite(x)) and np.allclose(M @ x, rhs, rtol=0.0, atol=1e-12 * (1.0 + np.abs(rhs).max())):
        return x
    return None


def _components(a: np.ndarray, b: np.ndarray, n: int) -> np.ndarray:
    """A label per robot 0..n-1 (the smallest robot of its component) for the links a[r] - b[r].

    Each round every link pulls both ends to the smaller label, then labels jump to their label's label:
    labels stay robots of their own component, only fall, and stop when every link's ends agree, so each
    component ends on its smallest robot (a few rounds of array operations, no per-link Python loop).
    """
    label = np.arange(n)
    while len(a):
        low = np.minimum(label[a], label[b])
        new = label.copy()
        np.minimum.at(new, a, low)
        np.minimum.at(new, b, low)
        new = new[new]
        if np.array_equal(new, label):
            break
        label = new
    return label
