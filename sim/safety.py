"""Robotarium-style barrier-certificate safety filter, applied last to every command.

`create_safety_filter(...)` returns a pure function `filter_fn(models, states, u_nominal) -> (u_safe, info)`
that solves one QP in all robots' inputs (rps's `barrier_certificates.py` style, with the box limits
inside the QP and mixed robot kinds): the inputs nearest the nominal ones in each output point's
velocity, under a pair row per pair closer than `pair_radius`, four wall rows per robot and the box.
Every row is an approach speed in m/s, with a robustness margin outside a barrier (so a push up to the
margin cannot lower any h) and a demanded escape speed inside it (so a push beyond it is held at a small
penetration); the filter is never told the disturbance. It is solved exactly by a dual active-set
projection (mrta.sim.projection), and by PIQP, the reference, wherever that does not certify its answer;
robots linked by no chain of binding pair rows are solved apart (`decompose`), which is still the
optimum of the one QP over the team (tests/sim/test_safety_clusters.py). On a failed or non-finite solve
the robots concerned get zero velocity (mrta.sim.isolation). The rows, the margin and recovery rules
and why both are needed: docs/method.md sec. 11.6 (and sec. 8 for the defaults).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import piqp

from mrta.sim import pair_kernel
from mrta.sim.cluster_projection import warm_up as _clusters_warm_up
from mrta.sim.filter_rows import (
    DISTURBANCE_MARGIN,
    MARGIN_BAND,
    RECOVERY_GAIN,
    RECOVERY_SPEED,
    FilterRows,
)
from mrta.sim.isolation import isolating
from mrta.sim.kinds import RobotModel
from mrta.sim.projection import warm_up as _project_warm_up
from mrta.sim.robotarium import BARRIER_GAIN, ROBOT_DIAMETER, SAFETY_RADIUS
from mrta.sim.safety_qp import (  # noqa: F401  (clusters, SPARSE_FROM: re-exported)
    SPARSE_FROM,
    _project,
    _project_clusters,
    _redundant,
    _Rows,
    _solve_filter_qp,
    _solve_lazy,
    clusters,
    project_whole_team,
)
from mrta.sim.team_floats import float_rows
from mrta.sim.team_rows import RowSpec, body_blocks, boundary_blocks, box_blocks, output_maps, pair_blocks, wall_margins
from mrta.sim.world import Arena

FilterFn = Callable[[Sequence[RobotModel], Sequence[np.ndarray], np.ndarray], tuple[np.ndarray, dict[str, Any]]]

# Up to this many robots the team's rows are built in plain floats (mrta.sim.team_floats), cheaper than small
# numpy operations; at 24 robots the per-pair Python costs more than the arrays (docs/performance.md sec. 4).
FLOAT_CHECK_UP_TO = 8


def create_safety_filter(
    arena: Arena = Arena(),
    safety_radius: float = SAFETY_RADIUS,
    barrier_gain: float = BARRIER_GAIN,
    boundary_gain: float | None = None,
    boundary_margin: float = ROBOT_DIAMETER / 2,
    magnitude_limits: Mapping[str, Sequence[float]] | None = None,
    cubic: bool = True,
    pair_radius: float = 1.0,
    recovery_speed: float = RECOVERY_SPEED,
    recovery_gain: float = RECOVERY_GAIN,
    disturbance_margin: float | Mapping[str, float] = DISTURBANCE_MARGIN,
    margin_band: float = MARGIN_BAND,
    boundary_disturbance: float | Mapping[str, float] = 0.0,
    skip_if_safe: bool = True,
    eps: float = 1e-9,
    decompose: bool = True,
    active_set: bool = True,
) -> FilterFn:
    """Build the barrier-certificate safety filter (the Robotarium's, with box limits and mixed kinds).

    Distances in m, speeds in m/s. arena: the walls (default the Robotarium's [-1.6, 1.6] x [-1, 1]);
    safety_radius: least distance between two output points; barrier_gain: the pair barriers' class-K gain
    (cubic: gain * h^3; cubic=False: linear, for small gains); boundary_gain: the walls' (default 0.4 *
    barrier_gain, as rps); boundary_margin: how far an output point stays inside the walls; magnitude_limits:
    per robot kind, |u| bounds replacing the model's u_max; pair_radius: pairs farther apart get no row.
    recovery_speed, recovery_gain: inside a barrier the escape speed demanded, recovery_gain (1/s) x the
    penetration up to recovery_speed (np.inf: no cap; with a zero gain and margin, the plain Robotarium rows).
    disturbance_margin: d_i, the push (one value, or per kind, others 0) each robot's rows tolerate: a pair
    row subtracts (d_i + d_j) x weight, a wall row d_i x weight, weight 1 inside the barrier fading to 0 at
    margin_band outside it (> 0; np.inf: constant). boundary_disturbance: the disturbance's known bound per
    kind (mrta.sim.dynamics.disturbance_bound of the regions): a wall row's margin is max(d_i, this).
    skip_if_safe: return u_nominal untouched when it satisfies every row (it is then the optimum). eps:
    PIQP's tolerances. decompose: drop the rows no input in the box can violate and solve each cluster of
    robots linked by pair rows apart (default); False: one dense PIQP QP over the team (the reference); both
    have the same optimum. active_set: with decompose, the exact dual active-set projection
    (mrta.sim.projection) first, PIQP where it does not certify (default).

    Returns ``filter_fn(models, states, u_nominal) -> (u_safe, info)``: one model and state per robot,
    u_nominal and u_safe (N, 2) native inputs; info {"status": "ok" | "fallback", "reason", "solver_status",
    "n_pairs" (pair rows built: 0 when a small team's nominal inputs passed the plain-float check), "qp",
    "n_qps" (PIQP QPs: 0 when the projection certified its answer, then "active_rows" its active set's
    size), "largest_qp", "exact" (a QP's answer certified as its optimum: False where PIQP's
    answer stands, within its tolerance eps), "isolated" (index -> why, for robots taken out: zero for them), "stopped" (robots
    given zero by a failed cluster)}. On a failed or non-finite solve the robots of the failing clusters get
    zero (status "fallback"). For column arrays (rps), wrap it with `mrta.sim.columns.pose_filter`.
    """
    if not margin_band > 0.0:
        raise ValueError(f"margin_band must be > 0 (np.inf: a constant margin), got {margin_band}")
    if not (recovery_speed >= 0.0 and recovery_gain >= 0.0):
        raise ValueError(f"recovery_speed {recovery_speed} and recovery_gain {recovery_gain} must be >= 0")
    rows = FilterRows(
        arena,
        safety_radius,
        barrier_gain,
        boundary_gain,
        boundary_margin,
        cubic,
        pair_radius,
        recovery_speed,
        recovery_gain,
        disturbance_margin,
        margin_band,
        boundary_disturbance,
    )
    pair_kernel.warm_up()  # the compiled kernels loaded now, not in a real-time loop's first step
    if decompose and active_set:
        _project_warm_up()
        _clusters_warm_up()
    limits = {k: np.asarray(v, dtype=float) for k, v in (magnitude_limits or {}).items()}
    # the float rows know only the models' own limits: not with magnitude_limits
    team = _TeamFilter(rows, bool(skip_if_safe and not limits), limits, skip_if_safe, eps, decompose, active_set)
    # a robot the filter cannot use, or a QP that fails, stops only the robots concerned (mrta.sim.isolation);
    # the clusters of a failed QP are judged with the models' own limits, so not with magnitude_limits
    return isolating(team, None if limits else rows)


@dataclass(frozen=True)
class _TeamFilter:
    """create_safety_filter's filter_fn, before isolation: its parameters and its stages."""

    rows: FilterRows  # the parameters, and the rows in plain floats
    small_floats: bool  # a small team's rows first in plain floats (mrta.sim.team_floats)
    limits: dict[str, np.ndarray]
    skip_if_safe: bool
    eps: float
    decompose: bool
    active_set: bool

    def __call__(
        self, models: Sequence[RobotModel], states: Sequence[np.ndarray], u_nominal: np.ndarray
    ) -> tuple[np.ndarray, dict[str, Any]]:
        n = len(models)
        u_nom = np.asarray(u_nominal, dtype=float)
        if len(states) != n or u_nom.shape != (n, 2):
            raise ValueError(f"{n} models, {len(states)} states, u_nominal {u_nom.shape}")
        xs = [np.asarray(x, dtype=float) for x in states]
        for m, x in zip(models, xs):
            if x.shape != (m.n_state,):
                raise ValueError(f"{m.kind} state shape {x.shape}, expected ({m.n_state},)")
        info: dict[str, Any] = {"status": "ok", "reason": "", "solver_status": None, "n_pairs": 0, "qp": False}
        info["exact"] = True  # until a QP's answer is PIQP's, not certified
        if n == 0:
            return np.zeros((0, 2)), info
        if not (np.all(np.isfinite(u_nom)) and np.all(np.isfinite(np.concatenate(xs)))):
            return _fallback(info, n, "non-finite state or command")
        small = float_rows(self.rows, models, xs, u_nom) if self.small_floats and n <= FLOAT_CHECK_UP_TO else None
        if small is True:
            return u_nom.copy(), info
        exact = _project(small[1], small[0]) if small is not None and self.decompose and self.active_set else None
        if small is not None and exact is not None:  # certified; else the numpy rows and the QP below decide
            info.update(qp=True, n_qps=0, largest_qp=0, active_rows=len(exact[1]))
            u = [
                (inv[0] * w0 + inv[1] * w1, inv[2] * w0 + inv[3] * w1)
                for inv, (w0, w1) in zip(small[2], exact[0].tolist())
            ]
            # rounding sits within ~1e-16 of the box: clip so limit checks pass
            lims = (m.input_limits for m in models)
            return np.array(
                [(min(max(u0, -l0), l0), min(max(u1, -l1), l1)) for (u0, u1), (l0, l1) in zip(u, lims)]
            ), info
        return self._by_numpy_rows(models, xs, u_nom, info)

    def _by_numpy_rows(
        self, models: Sequence[RobotModel], xs: list[np.ndarray], u_nom: np.ndarray, info: dict[str, Any]
    ) -> tuple[np.ndarray, dict[str, Any]]:
        n, r, limits = len(models), self.rows, self.limits
        u_lim = np.array([limits[m.kind] if m.kind in limits else m.input_limits for m in models], dtype=float)
        u_lim = u_lim.reshape(n, 2)
        d = np.array([r.d_of(m.kind) for m in models], dtype=float)
        d_wall = np.maximum(d, [r.wall(m.kind) for m in models])
        spec = RowSpec(r.rs, r.rg, r.band)
        with np.errstate(all="ignore"):  # overflow shows up as non-finite rows below
            p, J, c = output_maps(models, xs)
            pairs = pair_blocks(
                p, c, J, u_lim, r.safety_radius, r.barrier_gain, r.cubic, r.pair_radius, d, spec, self.decompose
            )
            inside = wall_margins(r.boundary_margin, models, xs, p)
            walls = boundary_blocks(p, c, J, u_lim, r.arena, inside, r.b_gain, r.cubic, d_wall, spec)
            info["n_pairs"] = len(pairs)
            if np.any(np.abs(np.linalg.det(J)) < 1e-12):
                return _fallback(info, n, "singular output map")
            J_inv = np.linalg.inv(J)
            body, _ = body_blocks(
                models,
                xs,
                J_inv,
                u_lim,
                r.safety_radius,
                r.barrier_gain,
                r.cubic,
                r.pair_radius,
                d,
                spec,
                self.decompose,
            )
            pairs = _Rows.concat([pairs, body])
        if not all(
            np.all(np.isfinite(b.ga)) and np.all(np.isfinite(b.gb)) and np.all(np.isfinite(b.h)) for b in (pairs, walls)
        ) or not np.all(u_lim >= 0):
            return _fallback(info, n, "non-finite constraint data")
        w_nom = np.einsum("nij,nj->ni", J, u_nom)
        if (
            self.skip_if_safe
            and np.all(np.abs(u_nom) <= u_lim)
            and np.all(pairs.lhs(w_nom) <= pairs.h)
            and np.all(walls.lhs(w_nom) <= walls.h)
        ):
            return u_nom.copy(), info
        return self._solve(w_nom, pairs, walls, box_blocks(J_inv, u_lim), J, J_inv, u_lim, info)

    def _solve(
        self,
        w_nom: np.ndarray,
        pairs: _Rows,
        walls: _Rows,
        box: _Rows,
        J: np.ndarray,
        J_inv: np.ndarray,
        u_lim: np.ndarray,
        info: dict[str, Any],
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """The QP over the rows, in w: by the projection, the lazy clusters or (not decompose) PIQP dense."""
        n = len(w_nom)
        statuses: list[str | None]
        w: np.ndarray | None
        if self.decompose:  # rows no input inside the box can violate leave the optimum as it is
            pairs, walls = pairs.take(~_redundant(pairs, J, u_lim)), walls.take(~_redundant(walls, J, u_lim))
            rows = _Rows.concat([pairs, walls, box])
            whole = self.active_set and project_whole_team(n, rows, w_nom)
            exact = _project(w_nom, rows) if whole else None
            by_cluster = _project_clusters(w_nom, rows) if self.active_set and not whole else None
            certified = True
            if exact is not None:  # certified: no PIQP QP
                (w, active), statuses, largest = exact, [], 0
                info["active_rows"] = len(active)
            elif by_cluster is not None:  # a larger team's clusters, each certified: no PIQP QP
                (w, info["active_rows"], _), statuses, largest = by_cluster, [], 0
            else:
                lazy, w, largest, certified = _solve_lazy(w_nom, rows, n, self.eps, self.skip_if_safe, self.active_set)
                statuses = list(lazy)
        else:
            # the reference: PIQP's dense solver on every row at once
            rows = _Rows.concat([pairs, walls, box])
            status, w, _ = _solve_filter_qp(w_nom, rows, self.eps, skip_if_safe=False, sparse=False)
            statuses, largest, certified = [status], n, False  # polished or not: not told
        bad = [name for name in statuses if name != piqp.PIQP_SOLVED.name]
        info.update(
            qp=True,
            solver_status=bad[0] if bad else (statuses[0] if statuses else None),
            n_qps=len(statuses),
            largest_qp=largest,
            exact=certified and w is not None,
        )
        if w is None:  # one cluster failed: the whole team stops, as with the one QP
            return _fallback(info, n, f"QP {bad[0]}" if bad else "QP returned non-finite values")
        u = np.einsum("nij,nj->ni", J_inv, w.reshape(n, 2))
        # Rounding (and interior-point slack) sits within ~eps of the box: clip so limit checks pass.
        return np.clip(u, -u_lim, u_lim), info


def _fallback(info: dict[str, Any], n: int, reason: str) -> tuple[np.ndarray, dict[str, Any]]:
    info.update(status="fallback", reason=reason, exact=False)
    return np.zeros((n, 2)), info
