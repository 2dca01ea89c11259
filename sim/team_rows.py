"""The team filter's rows over numpy arrays: pair, body, wall and box rows for every robot at once.

Each row is g_a . w_a + g_b . w_b <= h over the robots' output-point velocities w_i = J_i u_i
(mrta.sim.safety_qp._Rows), the right-hand side an allowed approach speed in m/s (`allowed_speed`). The
same rows one at a time in plain floats: mrta.sim.filter_rows. The rows and why: docs/method.md sec. 11.6.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from mrta.sim import pair_kernel
from mrta.sim.filter_rows import BODY_BAND, BODY_MARGIN, BODY_SLACK, FLAT, wall_margin
from mrta.sim.kinds import RobotModel
from mrta.sim.safety_qp import _Rows, _single
from mrta.sim.team_maps import groups, team_maps
from mrta.sim.world import Arena


def output_maps(
    models: Sequence[RobotModel], states: Sequence[np.ndarray]
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per robot: output point p, J = dp/dx g (p' = J u + c) and drift c = dp/dx f.

    From the kinds' plain-float maps (point, point_map: the same values as output and
    output_jacobian @ g, f), all robots of a kind at once (mrta.sim.team_maps); robot by robot when a state
    is not finite.
    """
    n = len(models)
    team = team_maps(models, states)
    if team is not None:
        return team.p, team.J, team.c
    xs = [x.tolist() for x in states]
    maps = [m.point_map(x) for m, x in zip(models, xs)]
    p = np.array([m.point(x) for m, x in zip(models, xs)], dtype=float).reshape(n, 2)
    return (
        p,
        np.array([jc[0] for jc in maps], dtype=float).reshape(n, 2, 2),
        np.array([jc[1] for jc in maps], dtype=float).reshape(n, 2),
    )


# The QP variable is w_i = J_i u_i, the input's share of p_i' (J is invertible for
# both kinds: the look-ahead point makes a unicycle act like a single integrator).
# The cost sum ||J_i (u_i - u_nom_i)||^2 is then ||w - w_nom||^2, a well-scaled
# identity even though it weighs a unicycle's omega by only l_p^2 = 0.0025, and
# every constraint is a row G w <= h.

# A demand of exactly the top speed leaves the QP a zero-width feasible set
# (PIQP then stops at its iteration limit): SUPPORT_SLACK keeps a sliver of slack.


@dataclass(frozen=True)
class RowSpec:
    """How a barrier row turns its clearance into an allowed approach speed (m/s)."""

    recovery_speed: float
    recovery_gain: float
    band: float


def pair_blocks(
    p: np.ndarray,
    c: np.ndarray,
    J: np.ndarray,
    u_lim: np.ndarray,
    safety_radius: float,
    gain: float,
    cubic: bool,
    pair_radius: float,
    margin: np.ndarray,
    spec: RowSpec,
    drop_redundant: bool = False,
    radii: np.ndarray | None = None,
) -> _Rows:
    """Collision rows -e_ij^T (p_i' - p_j') <= allowed_ij: a speed along e_ij = p_i - p_j.

    allowed_ij is gamma(h_ij) / (2 ||e_ij||) outside the safety radius, less the
    margin (d_i + d_j) * weight: the worst relative push along e. With radii (n,) the
    pair's radius is radii_i + radii_j + safety_radius (the body rows, body_blocks).

    drop_redundant: leave out, before building them, pairs far enough apart that no
    input in the box can violate their row (a subset of what _redundant drops: the same
    QP): outside the radius allowed >= barrier - (d_i + d_j) - |c_i| - |c_j|, and no input
    moves robot i faster than reach_i = sum_k |J_i[:, k]| u_lim_k along any row, so a row
    whose bound beats reach_i + reach_j (with a margin over rounding) never binds.
    Computed pair by pair in one compiled pass (mrta.sim.pair_kernel).
    """
    f = np.ascontiguousarray
    i, j, e_hat, rhs = pair_kernel.pair_rows(
        f(p, dtype=float),
        f(c, dtype=float),
        f(J, dtype=float),
        f(u_lim, dtype=float),
        f(margin, dtype=float),
        np.zeros(len(p)) if radii is None else f(radii, dtype=float),
        radii is not None,
        float(safety_radius),
        float(safety_radius**2),  # as the numpy rows squared a float radius: by pow
        float(gain),
        bool(cubic),
        float(pair_radius),
        float(spec.recovery_speed),
        float(spec.recovery_gain),
        float(spec.band),
        bool(drop_redundant),
    )
    return _Rows(i, -e_hat, j, e_hat, rhs)


def pair_dense(
    p: np.ndarray,
    c: np.ndarray,
    J: np.ndarray,
    u_lim: np.ndarray,
    safety_radius: float,
    gain: float,
    cubic: bool,
    pair_radius: float,
    margin: np.ndarray,
    spec: RowSpec,
) -> tuple[np.ndarray, np.ndarray]:
    """pair_blocks as a dense (G, h)."""
    rows = pair_blocks(p, c, J, u_lim, safety_radius, gain, cubic, pair_radius, margin, spec)
    return rows.dense(len(p)), rows.h


_NORMALS = np.array([[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, -1.0]])


def boundary_blocks(
    p: np.ndarray,
    c: np.ndarray,
    J: np.ndarray,
    u_lim: np.ndarray,
    arena: Arena,
    boundary_margin: np.ndarray,
    gain: float,
    cubic: bool,
    margin: np.ndarray,
    spec: RowSpec,
) -> _Rows:
    """Four rows per robot: p' towards each wall <= allowed(gamma_b(distance to the shrunk wall)), margin d_i.

    margin here is the wall margin: at least the disturbance bound of the robot's kind, so a push
    of known size cannot carry a robot through the wall (exp. 2's slope is the robot's top speed).
    Computed robot by robot in one compiled pass (mrta.sim.pair_kernel.wall_rows).
    """
    n, f = len(p), np.ascontiguousarray
    # the support: the top speed along +-x and +-y (the box is symmetric), sum_k |J_dk| u_lim_k
    h = pair_kernel.wall_rows(
        f(p, dtype=float),
        f(c, dtype=float),
        f(J, dtype=float),
        f(u_lim, dtype=float),
        f(np.broadcast_to(boundary_margin, (n,)), dtype=float),
        f(np.broadcast_to(margin, (n,)), dtype=float),
        np.array([arena.x_min, arena.x_max, arena.y_min, arena.y_max], dtype=float),
        float(gain),
        bool(cubic),
        float(spec.recovery_speed),
        float(spec.recovery_gain),
        float(spec.band),
    )
    return _single(np.repeat(np.arange(n), 4), np.tile(_NORMALS, (n, 1)), h)


def body_blocks(
    models: Sequence[RobotModel],
    xs: Sequence[np.ndarray],
    J_inv: np.ndarray,
    u_lim: np.ndarray,
    safety_radius: float,
    gain: float,
    cubic: bool,
    pair_radius: float,
    margin: np.ndarray,
    spec: RowSpec,
    drop: bool,
    unit: bool = True,
) -> tuple[_Rows, np.ndarray]:
    """The body rows in w (docs/safety.md sec. 1): per pair, -e_ij^T (c_i' - c_j') <= allowed on the body centres
    kept r_i + r_j + BODY_SLACK apart, c_i' = K_i u_i = K_i J_i^-1 w_i, the margin inside the barrier only
    (FilterRows.body_pair). A row no input moves (|K^T g| <= FLAT on both of its robots) is left out, and so is
    a pair whose pair row covers the bodies (FilterRows.body_pair); unit: each row scaled to unit norm. Returns
    (the rows, their e_ij (R, 2)), computed pair by pair (mrta.sim.pair_kernel.body_rows)."""
    n = len(models)
    team = team_maps(models, xs)
    if team is not None:
        cc, K, k = team.centre, team.K, team.k
        off = np.array(list(map(math.dist, team.p.tolist(), cc.tolist())), dtype=float)
    else:
        cc = np.array([m.centre(x.tolist()) for m, x in zip(models, xs)], dtype=float).reshape(n, 2)
        maps = [m.centre_map(x.tolist()) for m, x in zip(models, xs)]
        K = np.array([mk[0] for mk in maps], dtype=float).reshape(n, 2, 2)
        k = np.array([mk[1] for mk in maps], dtype=float).reshape(n, 2)
        off = np.array([math.dist(m.point(x.tolist()), c) for m, x, c in zip(models, xs, cc.tolist())], dtype=float)
    radii = _radii(models)
    spec = RowSpec(spec.recovery_speed, spec.recovery_gain, BODY_BAND)
    rows = pair_blocks(cc, k, K, u_lim, BODY_SLACK, gain, cubic, pair_radius, margin, spec, drop, radii=radii)
    f = np.ascontiguousarray
    a, ga, b, gb, h, e = pair_kernel.body_rows(
        rows.a,
        rows.b,
        f(rows.gb),
        rows.h,
        K,
        f(J_inv, dtype=float),
        radii,
        off.reshape(n),
        float(safety_radius),
        BODY_SLACK,
        FLAT,
        bool(unit),
    )
    return _Rows(a, ga, b, gb, h), e


def wall_margins(
    boundary_margin: float, models: Sequence[RobotModel], xs: Sequence[np.ndarray], p: np.ndarray
) -> np.ndarray:
    """Per robot, how far its output point stays inside the walls (mrta.sim.filter_rows.wall_margin)."""
    team = team_maps(models, xs)
    if team is None:
        return np.array([wall_margin(boundary_margin, m, x.tolist(), q) for m, x, q in zip(models, xs, p.tolist())])
    v = _radii(models) + np.array(list(map(math.dist, p.tolist(), team.centre.tolist())), dtype=float) + BODY_MARGIN
    return np.where(v > boundary_margin, v, float(boundary_margin))  # max(margin, v), as wall_margin's


def _radii(models: Sequence[RobotModel]) -> np.ndarray:
    radii = np.empty(len(models))
    for g in groups(models):
        radii[g.idx] = g.model.body_radius
    return radii


def boundary_dense(
    p: np.ndarray,
    c: np.ndarray,
    J: np.ndarray,
    u_lim: np.ndarray,
    arena: Arena,
    boundary_margin: np.ndarray,
    gain: float,
    cubic: bool,
    margin: np.ndarray,
    spec: RowSpec,
) -> tuple[np.ndarray, np.ndarray]:
    """boundary_blocks as a dense (G, h)."""
    rows = boundary_blocks(p, c, J, u_lim, arena, boundary_margin, gain, cubic, margin, spec)
    return rows.dense(len(p)), rows.h


def box_blocks(J_inv: np.ndarray, u_lim: np.ndarray) -> _Rows:
    """|u| <= u_lim as rows in w (u = J^-1 w), each scaled to unit norm."""
    n = len(u_lim)
    rows = np.concatenate([J_inv, -J_inv], axis=1)  # (n, 4, 2)
    norm = np.linalg.norm(rows, axis=2)
    h = np.concatenate([u_lim, u_lim], axis=1) / norm
    return _single(np.repeat(np.arange(n), 4), (rows / norm[:, :, None]).reshape(4 * n, 2), h.ravel())


def box_dense(J_inv: np.ndarray, u_lim: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """box_blocks as a dense (G, h)."""
    rows = box_blocks(J_inv, u_lim)
    return rows.dense(len(u_lim)), rows.h
