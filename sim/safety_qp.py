"""The team safety filter's QP, solved exactly and decomposed (mrta.sim.safety builds the rows).

The rows G w <= h over w = (w_1 .. w_n), w_i = J_i u_i in R^2, are kept sparse
(`_Rows`): at 100 robots a dense (rows, 2n) matrix costs more to build and scan
than the QP. `_solve_lazy` solves min ||w - w_nom||^2 over them cluster by
cluster, a pair row joining once it binds (the optimum of a relaxation that
satisfies every row is the optimum); `_solve` is PIQP, the reference engine,
and `_polish` makes its answer exact on the active set it points to.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import piqp

from mrta.sim.active_polish import _components, _polish_certified, polish_by_duals
from mrta.sim.active_polish import _polish as _polish  # re-exported


@dataclass(frozen=True)
class _Rows:
    """Filter rows  g_a . w_a + g_b . w_b <= h  over w = (w_1 .. w_n), w_i in R^2, kept sparse.

    A pair row touches robots a and b; a one-robot row (wall, box) has b = a and
    g_b = 0. At 100 robots the dense (rows, 2n) matrix is mostly zeros, and
    building and scanning it cost more than the QP.
    """

    a: np.ndarray  # (R,) int
    ga: np.ndarray  # (R, 2)
    b: np.ndarray  # (R,) int
    gb: np.ndarray  # (R, 2)
    h: np.ndarray  # (R,)

    def __len__(self) -> int:
        return len(self.h)

    def take(self, sel: Any) -> _Rows:
        return _Rows(self.a[sel], self.ga[sel], self.b[sel], self.gb[sel], self.h[sel])

    @staticmethod
    def concat(parts: Sequence[_Rows]) -> _Rows:
        return _Rows(*(np.concatenate([getattr(p, f) for p in parts]) for f in ("a", "ga", "b", "gb", "h")))

    def lhs(self, w: np.ndarray) -> np.ndarray:
        """G w for w (n, 2)."""
        out: np.ndarray = np.einsum("rd,rd->r", self.ga, w[self.a]) + np.einsum("rd,rd->r", self.gb, w[self.b])
        return out

    def local(self, robots: np.ndarray, n: int) -> _Rows:
        """These rows (all within `robots`, ascending) over w of `robots` alone, renumbered 0..len - 1."""
        index = np.full(n, -1)
        index[robots] = np.arange(len(robots))
        return _Rows(index[self.a], self.ga, index[self.b], self.gb, self.h)

    def csc(self, n: int) -> Any:
        """The rows as a scipy CSC matrix (R, 2n), no explicit zeros (a one-robot row's g_b), built as CSC
        directly (a COO matrix's conversion costs twice as much)."""
        from scipy import sparse as sp

        cols = np.concatenate([2 * self.a[:, None] + [0, 1], 2 * self.b[:, None] + [0, 1]], axis=1).ravel()
        data = np.concatenate([self.ga, self.gb], axis=1).ravel()
        rows = np.repeat(np.arange(len(self)), 4)
        keep = data != 0.0
        cols, data, rows = cols[keep], data[keep], rows[keep]
        order = np.argsort(cols * len(self) + rows, kind="stable")  # by column, then row
        indptr = np.zeros(2 * n + 1, dtype=np.int64)
        np.cumsum(np.bincount(cols, minlength=2 * n), out=indptr[1:])
        return sp.csc_matrix((data[order], rows[order], indptr), shape=(len(self), 2 * n))

    def dense(self, n: int) -> np.ndarray:
        """The rows as a dense (R, 2n) matrix."""
        G = np.zeros((len(self), n, 2))
        r = np.arange(len(self))
        G[r, self.a] += self.ga
        G[r, self.b] += self.gb
        return G.reshape(len(self), 2 * n)


def _single(robots: np.ndarray, g: np.ndarray, h: np.ndarray) -> _Rows:
    return _Rows(robots, g, robots, np.zeros_like(g), h)


# From this many variables (robots x 2) on, a cluster's QP goes to PIQP's sparse
# solver: its rows have at most 4 non-zeros, and a dense factorisation of a
# 100-robot cluster costs twice as much. Smaller ones stay dense (no scipy import:
# agents filter their own few rows).
SPARSE_FROM = 48
# m/s: a pair row this close to binding at the nominal inputs joins the first round's QPs with the violated
# ones (in a crowd they bind next: one larger QP costs less than a round for each; any rows keep it exact).
NEAR_SLACK = 0.05
# Up to this many robots a QP (the team's, or a cluster's in _solve_lazy) goes to the active-set projection
# first: its exchanges cost O(active rows^2) each, and a crowd of 100 (team100: ~160 active rows, more in a
# jam) costs more that way than by the lazy clusters and PIQP (docs/performance.md sec. 4).
ACTIVE_SET_UP_TO = 32
# A larger team is still projected whole while few of its pair rows are near binding (within NEAR_SLACK at the
# nominal inputs): the exchanges follow the rows that bind, not the robots. team64's spread grid has 64-127
# such rows and is cheaper projected whole; team100's crowd has over 200 and is not (docs/performance.md sec. 4).
PROJECT_NEAR_ROWS_UP_TO = 160


def project_whole_team(n: int, rows: _Rows, w_nom: np.ndarray) -> bool:
    """Whether the whole team's QP goes to the active-set projection first (else the lazy clusters)."""
    if n <= ACTIVE_SET_UP_TO:
        return True
    near = (rows.a != rows.b) & (rows.lhs(w_nom) > rows.h - NEAR_SLACK)
    return int(np.count_nonzero(near)) <= PROJECT_NEAR_ROWS_UP_TO


def _solve(w_nom: np.ndarray, G: Any, h: np.ndarray, eps: float, sparse: bool = False) -> tuple[Any, np.ndarray]:
    """PIQP on min ||w - w_nom||^2 s.t. G w <= h: (status, w); G dense, or a scipy sparse matrix with sparse=True."""
    status, w, _ = _solve_duals(w_nom, G, h, eps, sparse)
    return status, w


def _solve_duals(w_nom: np.ndarray, G: Any, h: np.ndarray, eps: float, sparse: bool) -> tuple[Any, np.ndarray, Any]:
    """_solve, and the rows' multipliers z (R,)."""
    n = w_nom.size
    if G.shape != (h.size, n) or w_nom.shape != (n,):
        raise ValueError(f"safety QP shapes: w {w_nom.shape}, G {G.shape}, h {h.shape}")
    # fresh per call: no warm-start state, so the filter stays pure
    solver = piqp.SparseSolver() if sparse else piqp.DenseSolver()
    solver.settings.verbose = False
    solver.settings.eps_abs = eps
    solver.settings.eps_rel = eps
    if sparse:
        from scipy import sparse as sp

        P = sp.csc_matrix((np.full(n, 2.0), np.arange(n), np.arange(n + 1)), shape=(n, n))  # 2 I
        solver.setup(P, -2.0 * w_nom, None, None, sp.csc_matrix(G), None, h.astype(float))
    else:
        solver.setup(
            np.asfortranarray(2.0 * np.eye(n)), -2.0 * w_nom, None, None, np.asfortranarray(G), None, h.astype(float)
        )
    status = solver.solve()
    return status, np.array(solver.result.x, copy=True), np.array(solver.result.z_u, copy=True)  # reused next solve


def _polish_exact(w: np.ndarray, w_nom: np.ndarray, rows: _Rows, z: Any) -> tuple[np.ndarray, bool]:
    """(w, exact) as _polish_certified, a sparse QP's first on the active set of its multipliers z (PIQP's):
    a jam's active rows are dependent, where _polish_certified finds no factor (mrta.sim.active_polish)."""
    if z is not None and 2 * len(w) >= SPARSE_FROM:
        exact = polish_by_duals(w_nom, rows, z)
        if exact is not None:
            return exact, True
    return _polish_certified(w, w_nom, rows)


def _row_robots(G: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    """(each row's first robot, a component label per robot) of rows G (R, 2n): robots linked by rows."""
    rows, robots = np.nonzero(np.any(G.reshape(len(G), n, 2) != 0.0, axis=2))
    first = np.zeros(len(G), dtype=int)
    first[rows[::-1]] = robots[::-1]  # the last write wins: each row's first robot
    return first, _components(first[rows], robots, n)


def _redundant(rows: _Rows, J: np.ndarray, u_lim: np.ndarray) -> np.ndarray:
    """Rows G w <= h (w_i = J_i u_i) that hold for every input in the box |u_i| <= u_lim_i.

    max over the box of G_r w = sum_i sum_k |(J_i^T G_ri)_k| u_lim_ik; a row whose
    h is above that bound (with a relative sliver for rounding) cannot be active.
    """

    def reach(g: np.ndarray, robots: np.ndarray) -> np.ndarray:
        out: np.ndarray = np.einsum("rk,rk->r", np.abs(np.einsum("rd,rdk->rk", g, J[robots])), u_lim[robots])
        return out

    out: np.ndarray = rows.h >= (reach(rows.ga, rows.a) + reach(rows.gb, rows.b)) * (1.0 + 1e-9) + 1e-12
    return out


def clusters(G: np.ndarray, n: int) -> list[np.ndarray]:
    """The robots (index arrays, ascending) of each independent block of rows G (R, 2n) over w (2n,).

    Two robots are in one cluster when a chain of rows links them (here: pair
    rows); a robot that shares no row with another is a cluster of its own.
    """
    label = _row_robots(G, n)[1]
    return [np.flatnonzero(label == c) for c in np.unique(label)]


def _solve_filter_qp(
    w_nom: np.ndarray,
    rows: _Rows,
    eps: float,
    skip_if_safe: bool,
    polish: bool = True,
    sparse: bool | None = None,
    active_set: bool = False,
) -> tuple[str | None, np.ndarray | None, Any]:
    """(status name or None, w (k, 2), PIQP's multipliers or None) for one filter QP over w_nom (k, 2); w None on a
    failed or non-finite solve.

    status None: no PIQP QP (w_nom safe, or active_set and the projection certified w: exact, no polish).
    sparse None: k * 2 >= SPARSE_FROM variables go to PIQP's sparse solver, built from the rows as they are."""
    if skip_if_safe and np.all(rows.lhs(w_nom) <= rows.h):
        return None, w_nom.copy(), None
    k = len(w_nom)
    exact = _project(w_nom, rows) if active_set and k <= ACTIVE_SET_UP_TO else None
    if exact is not None:
        return None, exact[0], None
    sparse = 2 * k >= SPARSE_FROM if sparse is None else sparse
    status, w, z = _solve_duals(w_nom.ravel(), rows.csc(k) if sparse else rows.dense(k), rows.h, eps, sparse)
    if status != piqp.PIQP_SOLVED or not np.all(np.isfinite(w)):
        return status.name, None, None
    w = w.reshape(k, 2)
    return status.name, _polish_exact(w, w_nom, rows, z)[0] if polish else w, z


def _project(w_nom: np.ndarray, rows: _Rows) -> tuple[np.ndarray, np.ndarray] | None:
    """(w (n, 2), active rows) of the filter QP by the dual active-set method (mrta.sim.projection), exact, or None
    where it does not certify its answer (infeasible, degenerate beyond its exchanges): then PIQP decides."""
    from mrta.sim.projection import SOLVED, project

    f = np.ascontiguousarray
    status, w, active = project(
        f(w_nom, dtype=float),
        f(rows.a, dtype=np.int64),
        f(rows.ga, dtype=float),
        f(rows.b, dtype=np.int64),
        f(rows.gb, dtype=float),
        f(rows.h, dtype=float),
        4 * len(rows) + 20,
    )
    return (w, active) if status == SOLVED else None


# A cluster of more robots goes to the lazy clusters and PIQP instead (a crowd: the projection's exchanges cost
# O(active rows^2); team100's jam binds ~220 pair rows in one cluster).
CLUSTER_ROBOTS_UP_TO = 64


def _project_clusters(w_nom: np.ndarray, rows: _Rows) -> tuple[np.ndarray, int, int] | None:
    """(w (n, 2), active rows, the most robots in one cluster) of the filter QP, projected cluster by cluster with
    rows joining as they bind (mrta.sim.cluster_projection), exact; None where it does not certify its answer."""
    from mrta.sim.cluster_projection import project_clusters
    from mrta.sim.projection import SOLVED

    f = np.ascontiguousarray
    status, w, active, _, largest = project_clusters(
        f(w_nom, dtype=float),
        f(rows.a, dtype=np.int64),
        f(rows.ga, dtype=float),
        f(rows.b, dtype=np.int64),
        f(rows.gb, dtype=float),
        f(rows.h, dtype=float),
        CLUSTER_ROBOTS_UP_TO,
    )
    return (w, active, largest) if status == SOLVED else None


def _solve_lazy(
    w_nom: np.ndarray, rows: _Rows, n: int, eps: float, skip_if_safe: bool, active_set: bool = False
) -> tuple[list[str], np.ndarray | None, int, bool]:
    """The filter QP, decomposed and with rows added as they bind: (status names, w (n, 2) or None,
    the most robots in one QP, whether w is certified exact: False where a PIQP answer's polish failed).

    A row (pair, wall or box) joins the QPs once it is violated: first at the nominal
    inputs (or within NEAR_SLACK of it), then at each round's answer. Clusters are the
    robots linked by the pair rows in use; a cluster no new row touches keeps its answer.
    When no row is violated, the answer solves a relaxation and satisfies every row, so
    it is the optimum of the whole QP. Most rows never bind (team100: of ~670 rows after
    the redundant ones, ~220 pair rows bind and no box row), so the QPs stay small. The
    rounds' answers are polished (_polish_exact) only once no row is violated, and checked
    again after it. (skip_if_safe=False: every row from the start, each cluster solved.)
    active_set: a cluster of up to ACTIVE_SET_UP_TO robots goes to the projection first (exact: not polished).
    """
    w = w_nom.copy()
    used = rows.lhs(w_nom) > rows.h - NEAR_SLACK if skip_if_safe else np.ones(len(rows), dtype=bool)
    dirty = np.zeros(n, dtype=bool)
    dirty[rows.a[used]] = dirty[rows.b[used]] = True
    if not skip_if_safe:
        dirty[:] = True
    rough = np.zeros(n, dtype=bool)  # solved by PIQP, not polished yet
    inexact = np.zeros(n, dtype=bool)  # PIQP's answer, its polish failed
    z = np.zeros(len(rows))  # each row's multiplier in its cluster's last PIQP QP
    statuses, largest = [], 0

    def cluster_qp(label: np.ndarray, c: int) -> tuple[np.ndarray, np.ndarray, _Rows]:
        robots, sel = np.flatnonzero(label == c), np.flatnonzero(used & (label[rows.a] == c))
        return robots, sel, rows.take(sel).local(robots, n)

    while True:
        label = _components(rows.a[used], rows.b[used], n)
        for c in np.unique(label[dirty]):
            robots, sel, qp_rows = cluster_qp(label, c)
            status, wc, zc = _solve_filter_qp(
                w_nom[robots], qp_rows, eps, skip_if_safe, polish=False, active_set=active_set
            )
            if status is not None:
                statuses.append(status)
                largest = max(largest, len(robots))
            if wc is None:
                return statuses, None, largest, False
            w[robots], inexact[robots] = wc, False
            rough[robots] = status is not None
            if zc is not None:
                z[sel] = zc
        new = ~used & (rows.lhs(w) > rows.h)
        if not new.any():
            if not rough.any():
                return statuses, w, largest, not inexact.any()
            for c in np.unique(label[rough]):
                robots, sel, qp_rows = cluster_qp(label, c)
                w[robots], exact = _polish_exact(w[robots], w_nom[robots], qp_rows, z[sel])
                inexact[robots] = not exact
            rough[:] = False
            new = ~used & (rows.lhs(w) > rows.h)
            if not new.any():
                return statuses, w, largest, not inexact.any()
        used |= new
        dirty[:] = False
        dirty[rows.a[new]] = dirty[rows.b[new]] = True
