"""One robot's own barrier filter solved by PIQP: the reference the agents' filter (mrta.sim.robot_filter) is
held to (tests/sim/test_robot_filter.py), built from the team filter's numpy rows (mrta.sim.team_rows)."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
import piqp

from mrta.sim.filter_rows import FLAT, PAIR_TOLERANCE, WALL_TOLERANCE, FilterRows
from mrta.sim.kinds import RobotModel
from mrta.sim.safety_qp import _polish, _single, _solve
from mrta.sim.team_rows import RowSpec, body_blocks, boundary_dense, box_dense, output_maps, pair_dense, wall_margins

# (model, x, u_nominal, others) -> (u_safe, info)
RobotFilterFn = Callable[..., tuple[np.ndarray, dict[str, Any]]]


def create_robot_filter(
    pair_tolerance: float = PAIR_TOLERANCE, wall_tolerance: float = WALL_TOLERANCE, eps: float = 1e-9, **params: Any
) -> RobotFilterFn:
    """One robot's own barrier filter (the agent's, after whatever sent the command): its input only.

    params: the team filter's rows' (mrta.sim.filter_rows.FilterRows: radius, gains, margins, ...). Returns
    `robot_fn(model, x, u_nominal, others=()) -> (u, info)`; `others` holds (model_j, x_j, pdot_j, cdot_j) for
    the robots it hears, their measured output-point and body-centre velocities, taken as their velocities
    over the coming interval. The rows are the team filter's that involve this robot:

        pair:  -e_ij^T w_i <= a_ij - (-e_ij^T pdot_j) + pair_tolerance    (team row: -e^T (w_i - w_j) <= a_ij)
        body:  the same on the body centres (cdot_j)
        wall:  the team filter's own four rows + wall_tolerance

    A command within |u| <= u_max that satisfies every row comes back unchanged, bit for bit; any other is
    replaced by the QP's answer, min ||w - w_nom||^2 over these rows and the box; when that is infeasible or
    fails, zero velocity.
    """
    rows = FilterRows(**params)
    if not (pair_tolerance >= 0.0 and wall_tolerance >= 0.0):
        raise ValueError("tolerances must be >= 0")

    def robot_fn(
        model: RobotModel, x: Any, u_nominal: Any, others: Sequence[Any] = ()
    ) -> tuple[np.ndarray, dict[str, Any]]:
        info: dict[str, Any] = {"status": "ok", "reason": "", "corrected": False, "n_pairs": 0}
        u = np.asarray(u_nominal, dtype=float)
        x = np.asarray(x, dtype=float)

        def stop(reason: str) -> tuple[np.ndarray, dict[str, Any]]:
            info.update(status="fallback", reason=reason, corrected=True)
            return np.zeros(2), info

        if u.shape != (2,) or x.shape != (model.n_state,):
            raise ValueError(f"u {u.shape}, x {x.shape} for a {model.kind}")
        if not (np.all(np.isfinite(u)) and np.all(np.isfinite(x))):
            return stop("non-finite state or command")
        models = [model] + [o[0] for o in others]
        xs = [x] + [np.asarray(o[1], dtype=float) for o in others]
        with np.errstate(all="ignore"):
            p, J, c = output_maps(models, xs)
            G, h, Gc, hc = _own_rows(rows, models, xs, p, J, c, others, pair_tolerance, wall_tolerance, info)
        if not (
            np.all(np.isfinite(G)) and np.all(np.isfinite(h)) and np.all(np.isfinite(Gc)) and np.all(np.isfinite(hc))
        ):
            return stop("non-finite constraint data")
        w_nom, lim = J[0] @ u, np.asarray(model.u_max, dtype=float)
        if np.all(np.abs(u) <= lim) and np.all(G @ w_nom <= h) and np.all(Gc @ u <= hc):
            return u, info
        if abs(np.linalg.det(J[0])) < 1e-12:
            return stop("singular output map")
        J_inv = np.linalg.inv(J[:1])
        Gu, hu = box_dense(J_inv, lim[None])
        G, h = np.vstack([G, Gc @ J_inv[0], Gu]), np.concatenate([h, hc, hu])
        status, w = _solve(w_nom, G, h, eps)
        if status != piqp.PIQP_SOLVED or not np.all(np.isfinite(w)):
            return stop(f"QP {status.name}")
        w = _polish(w[None], w_nom[None], _single(np.zeros(len(h), dtype=int), G, h))[0]
        info["corrected"] = True
        return np.clip(J_inv[0] @ w, -lim, lim), info

    return robot_fn


def _own_rows(
    rows: FilterRows,
    models: list[Any],
    xs: list[np.ndarray],
    p: np.ndarray,
    J: np.ndarray,
    c: np.ndarray,
    others: Sequence[Any],
    pair_tolerance: float,
    wall_tolerance: float,
    info: dict[str, Any],
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Robot 0's rows: (G, h) its pair and wall rows in w, (Gc, hc) its body rows in u."""
    n, spec, model = len(models), RowSpec(rows.rs, rows.rg, rows.band), models[0]
    pdot = np.array([np.asarray(o[2], dtype=float) for o in others], dtype=float).reshape(len(others), 2)
    u_lim = np.array([m.u_max for m in models], dtype=float).reshape(n, 2)
    d = np.array([rows.d_of(m.kind) for m in models])
    radius, gain, cubic, reach = rows.safety_radius, rows.barrier_gain, rows.cubic, rows.pair_radius
    Gp, hp = pair_dense(p, c, J, u_lim, radius, gain, cubic, reach, d, spec)
    mine = np.any(Gp[:, :2] != 0.0, axis=1)
    Gp, hp = Gp[mine], hp[mine]
    h_pair = hp - Gp[:, 2:] @ pdot.ravel() + pair_tolerance
    inside = wall_margins(rows.boundary_margin, models[:1], xs[:1], p[:1])
    d_wall = np.maximum(d[:1], rows.wall(model.kind))
    Gb, hb = boundary_dense(p[:1], c[:1], J[:1], u_lim[:1], rows.arena, inside, rows.b_gain, cubic, d_wall, spec)
    # the body rows in u (J^-1 = I): robot 0's side of those it can move
    eye = np.tile(np.eye(2), (n, 1, 1))
    bp, e = body_blocks(models, xs, eye, u_lim, radius, gain, cubic, reach, d, spec, False, False)
    own = (bp.a == 0) & (np.hypot(*bp.ga.T) > FLAT)
    cdot = np.array([np.asarray(o[3], dtype=float) for o in others], dtype=float).reshape(len(others), 2)
    Gc, hc = bp.ga[own], bp.h[own] - np.einsum("rd,rd->r", e[own], cdot[bp.b[own] - 1]) + pair_tolerance
    info["n_pairs"] = len(hp)
    return np.vstack([Gp[:, :2], Gb]), np.concatenate([h_pair, hb + wall_tolerance]), Gc, hc
