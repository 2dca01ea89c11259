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

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass

import numpy as np
import piqp

from mrta.sim.isolation import isolating
from mrta.sim.kinds import RobotModel
from mrta.sim.projection import warm_up as _project_warm_up
from mrta.sim.robot_filter import (
    BODY_BAND,
    BODY_SLACK,
    DISTURBANCE_MARGIN,
    FLAT,
    MARGIN_BAND,
    PAIR_TOLERANCE,
    RECOVERY_GAIN,
    RECOVERY_SPEED,
    SUPPORT_SLACK,
    WALL_TOLERANCE,
    FilterRows,
    box_rows,
    wall_margin,
)
from mrta.sim.robot_filter import per_kind as _per_kind
from mrta.sim.robotarium import BARRIER_GAIN, ROBOT_DIAMETER, SAFETY_RADIUS
from mrta.sim.safety_qp import (  # noqa: F401  (clusters, SPARSE_FROM: re-exported)
    SPARSE_FROM,
    _polish,
    _project,
    _redundant,
    _Rows,
    _single,
    _solve,
    _solve_filter_qp,
    _solve_lazy,
    clusters,
    project_whole_team,
)
from mrta.sim.world import Arena, upper_pairs

FilterFn = Callable[[Sequence[RobotModel], Sequence[np.ndarray], np.ndarray], tuple[np.ndarray, dict]]
# One robot's own filter (create_robot_filter): (model, x, u_nominal, others) -> (u_safe, info).
RobotFilterFn = Callable[..., tuple[np.ndarray, dict]]


def _gamma(h: np.ndarray, gain: float, cubic: bool) -> np.ndarray:
    # The Robotarium's cube: gain*h^3 is negligible far from the boundary (the
    # barrier stays out of the way of the task controller) and flattens as
    # h -> 0, so the allowed approach speed falls smoothly to zero and the Euler
    # step (dt = 0.033) does not overshoot. A linear gain brakes from far away
    # or, with gain*dt > 1, lets one step jump the barrier; it is kept as an
    # option (cubic=False) for small gains.
    return gain * h**3 if cubic else gain * h


def _output_maps(models: Sequence[RobotModel], states: Sequence[np.ndarray]):
    """Per robot: output point p, J = dp/dx g (p' = J u + c) and drift c = dp/dx f.

    From the kinds' plain-float maps (point, point_map: the same values as output and
    output_jacobian @ g, f): one call each per robot instead of four small numpy products.
    """
    n = len(models)
    xs = [x.tolist() for x in states]
    maps = [m.point_map(x) for m, x in zip(models, xs)]
    p = np.array([m.point(x) for m, x in zip(models, xs)], dtype=float).reshape(n, 2)
    return (
        p,
        np.array([jc[0] for jc in maps], dtype=float).reshape(n, 2, 2),
        np.array([jc[1] for jc in maps], dtype=float).reshape(n, 2),
    )


# Up to this many robots the team's rows are built in plain floats (_float_rows), cheaper than small numpy
# operations; at 24 robots the per-pair Python costs more than the arrays (docs/performance.md sec. 4).
FLOAT_CHECK_UP_TO = 8


def _float_rows(rows_of: FilterRows, models: Sequence[RobotModel], xs: Sequence[np.ndarray], u_nom: np.ndarray):
    """The team's rows in plain floats, by the robots' own arithmetic (mrta.sim.robot_filter.FilterRows): True when
    the nominal inputs pass every row and the box (they are then the QP's optimum), else (rows with the box
    rows, w_nom (n, 2), J^-1 per robot) for the QP; None when a row is not finite or a J is singular (the
    numpy rows decide).

    The pair row -e.(w_i - w_j) <= a_ij is checked as the numpy rows' lhs adds it up, (-e.w_i) + (e.w_j);
    a decision at a row's rounding edge is harmless either way: the QP's answer is then within rounding of
    u_nom (tests/sim/test_safety_clusters.py holds the two paths together).
    """
    states, inputs = [x.tolist() for x in xs], u_nom.tolist()
    maps = [m.point_map(x) for m, x in zip(models, states)]
    w = [(J[0] * u0 + J[1] * u1, J[2] * u0 + J[3] * u1) for (J, _), (u0, u1) in zip(maps, inputs)]
    lims = [m.input_limits for m in models]
    safe = all(abs(u0) <= l0 and abs(u1) <= l1 for (u0, u1), (l0, l1) in zip(inputs, lims))
    a, ga, b, gb, h = [], [], [], [], []
    try:
        for i, (m, x, (J, c)) in enumerate(zip(models, states, maps)):
            p, d_i, (wx, wy) = m.point(x), rows_of.d_of(m.kind), w[i]
            for j in range(i + 1, len(models)):
                row = rows_of.pair(p, J, c, lims[i], d_i, models[j], states[j])
                if row is not None:
                    nx, ny, rhs = row
                    a.append(i), ga.append((-nx, -ny)), b.append(j), gb.append((nx, ny)), h.append(rhs)
                    safe = safe and (-nx * wx + -ny * wy) + (nx * w[j][0] + ny * w[j][1]) <= rhs
            margin = wall_margin(rows_of.boundary_margin, m, x, p)
            for n0, n1, rhs in rows_of.walls(p, J, c, lims[i], max(d_i, rows_of.wall(m.kind)), margin):
                a.append(i), ga.append((n0, n1)), b.append(i), gb.append((0.0, 0.0)), h.append(rhs)
                safe = safe and n0 * wx + n1 * wy <= rhs
        body, body_safe = _float_body_rows(rows_of, models, states, inputs)
    except (OverflowError, ZeroDivisionError):
        return None
    if not all(math.isfinite(v) for v in h) or not all(math.isfinite(row[-1]) for row in body):
        return None
    if safe and body_safe:
        return True
    invs = []  # the box's rows and J^-1 per robot
    for i, ((J, _), lim) in enumerate(zip(maps, lims)):
        box = box_rows(J, lim)
        if box is None:
            return None
        for n0, n1, rhs in box[0]:
            a.append(i), ga.append((n0, n1)), b.append(i), gb.append((0.0, 0.0)), h.append(rhs)
        invs.append(box[1])
    for i, (g0, g1), j, (k0, k1), rhs in body:  # g . u_i + k . u_j <= rhs in w (u = J^-1 w), a unit row
        inv, inv_j = invs[i], invs[j]
        a0, a1 = g0 * inv[0] + g1 * inv[2], g0 * inv[1] + g1 * inv[3]
        b0, b1 = k0 * inv_j[0] + k1 * inv_j[2], k0 * inv_j[1] + k1 * inv_j[3]
        norm = math.sqrt((a0 * a0 + a1 * a1) + (b0 * b0 + b1 * b1))
        a.append(i), ga.append((a0 / norm, a1 / norm)), b.append(j), gb.append((b0 / norm, b1 / norm))
        h.append(rhs / norm)
    return _Rows(np.array(a), np.array(ga), np.array(b), np.array(gb), np.array(h)), np.array(w), invs


def _float_body_rows(rows_of: FilterRows, models, states, inputs) -> tuple:
    """The team's body rows in plain floats, (i, g_i, j, g_j, rhs): g_i . u_i + g_j . u_j <= rhs in the inputs,
    those no input moves left out; and whether the inputs `inputs` satisfy them all."""
    rows, safe = [], True
    cmaps = [m.centre_map(x) for m, x in zip(models, states)]
    for i, (m, x, (K, k)) in enumerate(zip(models, states, cmaps)):
        c, lim = m.centre(x), m.input_limits
        for j in range(i + 1, len(models)):
            d_i, offset = rows_of.d_of(m.kind), math.dist(m.point(x), c)
            row = rows_of.body_pair(c, (K, k), lim, d_i, m.body_radius, offset, models[j], states[j])
            if row is not None:
                (nx, ny, rhs), L = row, cmaps[j][0]
                g, g_j = (
                    (-(nx * K[0] + ny * K[2]), -(nx * K[1] + ny * K[3])),
                    (nx * L[0] + ny * L[2], nx * L[1] + ny * L[3]),
                )
                rows.append((i, g, j, g_j, rhs))
    rows = [r for r in rows if math.hypot(*r[1]) > FLAT or math.hypot(*r[3]) > FLAT]
    for i, g, j, g_j, rhs in rows:
        u, u_j = inputs[i], inputs[j]
        safe = safe and (g[0] * u[0] + g[1] * u[1]) + (g_j[0] * u_j[0] + g_j[1] * u_j[1]) <= rhs
    return rows, safe


# The QP variable is w_i = J_i u_i, the input's share of p_i' (J is invertible for
# both kinds: the look-ahead point makes a unicycle act like a single integrator).
# The cost sum ||J_i (u_i - u_nom_i)||^2 is then ||w - w_nom||^2, a well-scaled
# identity even though it weighs a unicycle's omega by only l_p^2 = 0.0025, and
# every constraint is a row G w <= h.

# A demand of exactly the top speed leaves the QP a zero-width feasible set
# (PIQP then stops at its iteration limit): SUPPORT_SLACK keeps a sliver of slack.


@dataclass(frozen=True)
class _RowSpec:
    """How a barrier row turns its clearance into an allowed approach speed (m/s)."""

    recovery_speed: float
    recovery_gain: float
    band: float


def _margin_weight(clearance, band):
    """1 on and inside a barrier, falling linearly to 0 at `band` metres outside it."""
    return np.clip(1.0 - clearance / band, 0.0, 1.0)


def _allowed_speed(barrier, clearance, margin, drift, support, spec: _RowSpec):
    """The right-hand side of a row "input's approach speed <= allowed".

    barrier: gamma(h) / |dh/dp|, the plain Robotarium bound; clearance: metres
    outside the barrier (< 0 inside); margin: the worst push along the row;
    drift: the modelled drift's share (f, zero for both robot kinds here);
    support: the fastest the row's robots can move away along it.
    """
    # Inside the barrier the cube is almost flat (~1e-3 m/s at the collision
    # distance): escalate linearly with the penetration instead, up to
    # recovery_speed, so a push larger than the margin meets a growing
    # resistance and is held at a penetration of (push - margin) / recovery_gain.
    allowed = np.where(clearance < 0.0, np.minimum(barrier, spec.recovery_gain * clearance), barrier)
    allowed = np.maximum(allowed, -spec.recovery_speed)
    # The margin comes on top (inside the radius too); it fades out within
    # `band` of the barrier so that it does not brake robots far apart.
    allowed = allowed - margin * _margin_weight(clearance, spec.band) + drift
    if np.isfinite(spec.recovery_speed):
        # Never ask for more than the robots can produce along the row: one row
        # alone then always has a solution.
        allowed = np.maximum(allowed, -(1.0 - SUPPORT_SLACK) * support)
    return allowed


def _support(J, u_lim, n_hat):
    """max over the box |u| <= u_lim of n_hat^T J u: a robot's top output speed along n_hat."""
    return np.sum(np.abs(np.einsum("rdk,rd->rk", J, n_hat)) * u_lim, axis=1)


def _pair_blocks(
    p,
    c,
    J,
    u_lim,
    safety_radius,
    gain,
    cubic,
    pair_radius,
    margin,
    spec: _RowSpec,
    drop_redundant: bool = False,
    radii=None,
) -> _Rows:
    """Collision rows -e_ij^T (p_i' - p_j') <= allowed_ij: a speed along e_ij = p_i - p_j.

    allowed_ij is gamma(h_ij) / (2 ||e_ij||) outside the safety radius, less the
    margin (d_i + d_j) * weight: the worst relative push along e. With radii (n,) the
    pair's radius is radii_i + radii_j + safety_radius (the body rows, _body_blocks).

    drop_redundant: leave out, before building them, pairs far enough apart that no
    input in the box can violate their row (a subset of what _redundant drops: the same
    QP, from a few array operations over all n^2/2 pairs instead of the full rows).
    """
    i, j = upper_pairs(len(p))
    ex, ey = p[i, 0] - p[j, 0], p[i, 1] - p[j, 1]  # by coordinate: a gather of 2-d rows costs 2x
    dist = np.sqrt(ex * ex + ey * ey)
    keep = np.flatnonzero(dist < pair_radius)
    i, j, dist = i[keep], j[keep], dist[keep]
    r = safety_radius if radii is None else (radii[i] + radii[j]) + safety_radius
    if drop_redundant:
        # Outside the radius allowed >= barrier - (d_i + d_j) - |c_i| - |c_j|, and no input
        # moves robot i faster than reach_i = sum_k |J_i[:, k]| u_lim_k along any row: a row
        # whose bound beats reach_i + reach_j (with a margin over rounding) never binds.
        reach = np.sum(np.hypot(J[:, 0, :], J[:, 1, :]) * u_lim, axis=1) + margin + np.hypot(c[:, 0], c[:, 1])
        with np.errstate(all="ignore"):
            far = (dist >= r) & (
                _gamma(dist**2 - r**2, gain, cubic) / (2.0 * np.maximum(dist, 1e-9))
                >= (reach[i] + reach[j]) * (1.0 + 1e-6) + 1e-9
            )
        near = ~far
        keep, i, j, dist = keep[near], i[near], j[near], dist[near]
        r = r if radii is None else r[near]
    e = np.stack([ex[keep], ey[keep]], axis=1)
    safe_d = np.maximum(dist, 1e-9)
    # Coincident points have no direction: push apart along x (any fixed choice works).
    e_hat = np.where(dist[:, None] > 1e-9, e / safe_d[:, None], [1.0, 0.0])
    barrier = _gamma(dist**2 - r**2, gain, cubic) / (2.0 * safe_d)
    support = _support(J[i], u_lim[i], e_hat) + _support(J[j], u_lim[j], e_hat)
    drift = np.einsum("rd,rd->r", e_hat, c[i] - c[j])
    rhs = _allowed_speed(barrier, dist - r, margin[i] + margin[j], drift, support, spec)
    return _Rows(i, -e_hat, j, e_hat, rhs)


def _pair_rows(p, c, J, u_lim, safety_radius, gain, cubic, pair_radius, margin, spec: _RowSpec):
    """_pair_blocks as a dense (G, h)."""
    rows = _pair_blocks(p, c, J, u_lim, safety_radius, gain, cubic, pair_radius, margin, spec)
    return rows.dense(len(p)), rows.h


_NORMALS = np.array([[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, -1.0]])


def _boundary_blocks(p, c, J, u_lim, arena, boundary_margin, gain, cubic, margin, spec: _RowSpec) -> _Rows:
    """Four rows per robot: p' towards each wall <= allowed(gamma_b(distance to the shrunk wall)), margin d_i.

    margin here is the wall margin: at least the disturbance bound of the robot's kind, so a push
    of known size cannot carry a robot through the wall (exp. 2's slope is the robot's top speed).
    """
    n = len(p)
    dists = np.stack(
        [
            arena.x_max - boundary_margin - p[:, 0],
            p[:, 0] - arena.x_min - boundary_margin,
            arena.y_max - boundary_margin - p[:, 1],
            p[:, 1] - arena.y_min - boundary_margin,
        ],
        axis=1,
    )
    # Top speed along +-x and +-y (the box is symmetric): sum_k |J_dk| u_lim_k.
    support = np.einsum("ndk,nk->nd", np.abs(J), u_lim)[:, [0, 0, 1, 1]]
    h = _allowed_speed(_gamma(dists, gain, cubic), dists, margin[:, None], -c @ _NORMALS.T, support, spec)
    return _single(np.repeat(np.arange(n), 4), np.tile(_NORMALS, (n, 1)), h.ravel())


def _body_blocks(
    models, xs, J_inv, u_lim, safety_radius, gain, cubic, pair_radius, margin, spec, drop, unit: bool = True
):
    """The body rows in w (docs/safety.md sec. 1): per pair, -e_ij^T (c_i' - c_j') <= allowed on the body centres
    kept r_i + r_j + BODY_SLACK apart, c_i' = K_i u_i = K_i J_i^-1 w_i, the margin inside the barrier only
    (FilterRows.body_pair). A row no input moves (|K^T g| <= FLAT on both of its robots) is left out, and so is a pair whose pair row covers the bodies (FilterRows.body_pair); unit:
    each row scaled to unit norm. Returns (the rows, their e_ij (R, 2))."""
    n = len(models)
    cc = np.array([m.centre(x.tolist()) for m, x in zip(models, xs)], dtype=float).reshape(n, 2)
    maps = [m.centre_map(x.tolist()) for m, x in zip(models, xs)]
    K = np.array([mk[0] for mk in maps], dtype=float).reshape(n, 2, 2)
    k = np.array([mk[1] for mk in maps], dtype=float).reshape(n, 2)
    radii = np.array([m.body_radius for m in models], dtype=float)
    spec = _RowSpec(spec.recovery_speed, spec.recovery_gain, BODY_BAND)
    rows = _pair_blocks(cc, k, K, u_lim, BODY_SLACK, gain, cubic, pair_radius, margin, spec, drop, radii=radii)
    off = np.array([math.dist(m.point(x.tolist()), c) for m, x, c in zip(models, xs, cc.tolist())])
    rows = rows.take(~(safety_radius >= ((radii[rows.a] + radii[rows.b]) + BODY_SLACK + off[rows.a]) + off[rows.b]))
    ga, gb = (np.einsum("rd,rdk->rk", g, K[r]) for g, r in ((rows.ga, rows.a), (rows.gb, rows.b)))  # in u
    keep = (np.hypot(ga[:, 0], ga[:, 1]) > FLAT) | (np.hypot(gb[:, 0], gb[:, 1]) > FLAT)
    ga, gb = (np.einsum("rk,rkd->rd", g, J_inv[r]) for g, r in ((ga, rows.a), (gb, rows.b)))
    e = rows.gb
    if not unit:
        return _Rows(rows.a, ga, rows.b, gb, rows.h).take(keep), e[keep]
    norm = np.sqrt(np.sum(ga * ga, axis=1) + np.sum(gb * gb, axis=1))  # unit rows, as the others: well scaled
    with np.errstate(all="ignore"):
        unit_rows = _Rows(rows.a, ga / norm[:, None], rows.b, gb / norm[:, None], rows.h / norm)
    return unit_rows.take(keep), e[keep]


def _wall_margins(boundary_margin: float, models, xs, p: np.ndarray) -> np.ndarray:
    """Per robot, how far its output point stays inside the walls (mrta.sim.robot_filter.wall_margin)."""
    return np.array([wall_margin(boundary_margin, m, x.tolist(), q) for m, x, q in zip(models, xs, p.tolist())])


def _boundary_rows(p, c, J, u_lim, arena, boundary_margin, gain, cubic, margin, spec: _RowSpec):
    """_boundary_blocks as a dense (G, h)."""
    rows = _boundary_blocks(p, c, J, u_lim, arena, boundary_margin, gain, cubic, margin, spec)
    return rows.dense(len(p)), rows.h


def _box_blocks(J_inv, u_lim) -> _Rows:
    """|u| <= u_lim as rows in w (u = J^-1 w), each scaled to unit norm."""
    n = len(u_lim)
    rows = np.concatenate([J_inv, -J_inv], axis=1)  # (n, 4, 2)
    norm = np.linalg.norm(rows, axis=2)
    h = np.concatenate([u_lim, u_lim], axis=1) / norm
    return _single(np.repeat(np.arange(n), 4), (rows / norm[:, :, None]).reshape(4 * n, 2), h.ravel())


def _box_rows(J_inv, u_lim):
    """_box_blocks as a dense (G, h)."""
    rows = _box_blocks(J_inv, u_lim)
    return rows.dense(len(u_lim)), rows.h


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

    Parameters
    ----------
    arena : Arena
        The walls, m (default the Robotarium's [-1.6, 1.6] x [-1, 1]).
    safety_radius : float
        Least distance between two robots' output points, m (default 0.17).
    barrier_gain : float
        Gain of the pair barriers' class-K function (cubic: gain * h^3), default 100.
    boundary_gain : float, optional
        Gain of the wall barriers; default 0.4 * barrier_gain (Robotarium).
    boundary_margin : float
        How far an output point stays inside the walls, m (default a robot's radius).
    magnitude_limits : mapping of str to (2,) floats, optional
        Per robot kind, |u| bounds replacing the model's u_max (native units).
    cubic : bool
        Cubic class-K function (default, as rps) or linear (for small gains).
    pair_radius : float
        Pairs farther apart than this (m) get no row (default 1).
    recovery_speed : float
        The largest escape speed (m/s, margin not included) demanded from
        robots already inside a barrier, reached at a penetration of
        recovery_speed / recovery_gain; with the margin it never exceeds what
        the robots can produce along the row. np.inf: no cap at all (with
        recovery_gain = 0 and disturbance_margin = 0, the plain Robotarium rows).
    recovery_gain : float
        Escape speed per metre of penetration, 1/s.
    disturbance_margin : float or mapping of str to float
        d_i, the largest output-point velocity disturbance (m/s) each robot's
        rows tolerate without entering a barrier: one value, or one per robot
        kind (kinds not named get 0). A pair row subtracts (d_i + d_j) * weight,
        a wall row d_i * weight, weight = 1 on and inside the barrier, fading
        to 0 at margin_band outside it.
    margin_band : float
        Distance outside a barrier over which its margin fades out, m (> 0; np.inf: constant).
    boundary_disturbance : float or mapping of str to float
        The known bound (m/s) of the disturbance per robot kind (one value, or
        one per kind; mrta.sim.world.disturbance_bound of the scenario's regions): a
        wall row's margin is max(d_i, this), so the boundary holds against a
        push of that size, not only against the margin the pair rows tolerate.
    skip_if_safe : bool
        Return u_nominal untouched, without solving, when it already satisfies
        every row (it is then the QP's unique optimum anyway).
    eps : float
        PIQP's absolute and relative tolerance.
    decompose : bool
        Drop the rows no input in the box can violate and solve each
        independent cluster of robots (linked by pair rows) as its own QP,
        skipping a cluster whose nominal inputs are safe (default); False: one
        QP over the whole team (PIQP, dense: the reference). Both have the same optimum.
    active_set : bool
        With decompose: solve the QP by the exact dual active-set projection
        (mrta.sim.projection) first, PIQP where it does not certify (default);
        False: PIQP for every QP.

    Returns
    -------
    FilterFn
        ``filter_fn(models, states, u_nominal) -> (u_safe, info)``: models and
        states one per robot (states of each model's n_state), u_nominal and
        u_safe (N, 2) native inputs; info {"status": "ok" | "fallback",
        "reason", "solver_status", "n_pairs" (pair rows built: 0 when a small team's nominal inputs
        passed the plain-float check), "qp", "n_qps" (PIQP QPs: 0 when the projection certified its
        answer, then "active_rows" its active set's size), "largest_qp", "isolated" (index -> why, for
        robots taken out: zero for them), "stopped" (robots given zero by a failed cluster)}. On a failed
        or non-finite solve the robots of the failing clusters get zero (status "fallback"). For column arrays
        (rps), wrap it with `mrta.sim.columns.pose_filter`.
    """
    b_gain = 0.4 * barrier_gain if boundary_gain is None else boundary_gain
    limits = {k: np.asarray(v, dtype=float) for k, v in (magnitude_limits or {}).items()}
    per_kind = isinstance(disturbance_margin, Mapping)
    margins = {k: float(v) for k, v in disturbance_margin.items()} if per_kind else {}
    d_all = 0.0 if per_kind else float(disturbance_margin)
    if not all(np.isfinite(v) and v >= 0.0 for v in [d_all, *margins.values()]):
        raise ValueError(f"disturbance_margin must be finite and >= 0, got {disturbance_margin}")
    if not margin_band > 0.0:
        raise ValueError(f"margin_band must be > 0 (np.inf: a constant margin), got {margin_band}")
    if not (recovery_speed >= 0.0 and recovery_gain >= 0.0):
        raise ValueError(f"recovery_speed {recovery_speed} and recovery_gain {recovery_gain} must be >= 0")
    spec = _RowSpec(float(recovery_speed), float(recovery_gain), float(margin_band))
    wall = _per_kind(boundary_disturbance, "boundary_disturbance")
    if decompose and active_set:
        _project_warm_up()  # the compiled kernel loaded now, not in a real-time loop's first QP
    # the robots' own rows know only their models' limits
    rows_of = (
        FilterRows(
            arena,
            safety_radius,
            barrier_gain,
            b_gain,
            boundary_margin,
            cubic,
            pair_radius,
            recovery_speed,
            recovery_gain,
            disturbance_margin,
            margin_band,
            boundary_disturbance,
        )
        if skip_if_safe and not limits
        else None
    )

    def filter_fn(
        models: Sequence[RobotModel], states: Sequence[np.ndarray], u_nominal: np.ndarray
    ) -> tuple[np.ndarray, dict]:
        n = len(models)
        u_nom = np.asarray(u_nominal, dtype=float)
        if len(states) != n or u_nom.shape != (n, 2):
            raise ValueError(f"{n} models, {len(states)} states, u_nominal {u_nom.shape}")
        xs = [np.asarray(x, dtype=float) for x in states]
        for m, x in zip(models, xs):
            if x.shape != (m.n_state,):
                raise ValueError(f"{m.kind} state shape {x.shape}, expected ({m.n_state},)")
        info = {"status": "ok", "reason": "", "solver_status": None, "n_pairs": 0, "qp": False}

        def fallback(reason: str):
            info.update(status="fallback", reason=reason)
            return np.zeros((n, 2)), info

        if n == 0:
            return np.zeros((0, 2)), info
        if not (np.all(np.isfinite(u_nom)) and np.all(np.isfinite(np.concatenate(xs)))):
            return fallback("non-finite state or command")
        small = _float_rows(rows_of, models, xs, u_nom) if rows_of is not None and n <= FLOAT_CHECK_UP_TO else None
        if small is True:
            return u_nom.copy(), info
        exact = _project(small[1], small[0]) if small is not None and decompose and active_set else None
        if exact is not None:  # certified; else the numpy rows and the QP below decide
            info.update(qp=True, n_qps=0, largest_qp=0, active_rows=len(exact[1]))
            u = [
                (inv[0] * w0 + inv[1] * w1, inv[2] * w0 + inv[3] * w1)
                for inv, (w0, w1) in zip(small[2], exact[0].tolist())
            ]
            # rounding sits within ~1e-16 of the box: clip so limit checks pass
            return np.array(
                [
                    (min(max(u0, -l0), l0), min(max(u1, -l1), l1))
                    for (u0, u1), (l0, l1) in zip(u, (m.input_limits for m in models))
                ]
            ), info
        u_lim = np.array([limits[m.kind] if m.kind in limits else m.input_limits for m in models], dtype=float).reshape(
            n, 2
        )
        d = np.array([margins.get(m.kind, d_all) for m in models], dtype=float)
        d_wall = np.maximum(d, [wall(m.kind) for m in models])
        with np.errstate(all="ignore"):  # overflow shows up as non-finite rows below
            p, J, c = _output_maps(models, xs)
            pairs = _pair_blocks(
                p, c, J, u_lim, safety_radius, barrier_gain, cubic, pair_radius, d, spec, drop_redundant=decompose
            )
            inside = _wall_margins(boundary_margin, models, xs, p)
            walls = _boundary_blocks(p, c, J, u_lim, arena, inside, b_gain, cubic, d_wall, spec)
            info["n_pairs"] = len(pairs)
            if np.any(np.abs(np.linalg.det(J)) < 1e-12):
                return fallback("singular output map")
            J_inv = np.linalg.inv(J)
            body, _ = _body_blocks(
                models, xs, J_inv, u_lim, safety_radius, barrier_gain, cubic, pair_radius, d, spec, decompose
            )
            pairs = _Rows.concat([pairs, body])
        if not all(
            np.all(np.isfinite(r.ga)) and np.all(np.isfinite(r.gb)) and np.all(np.isfinite(r.h)) for r in (pairs, walls)
        ) or not np.all(u_lim >= 0):
            return fallback("non-finite constraint data")
        w_nom = np.einsum("nij,nj->ni", J, u_nom)
        if (
            skip_if_safe
            and np.all(np.abs(u_nom) <= u_lim)
            and np.all(pairs.lhs(w_nom) <= pairs.h)
            and np.all(walls.lhs(w_nom) <= walls.h)
        ):
            return u_nom.copy(), info
        box = _box_blocks(J_inv, u_lim)
        if decompose:  # rows no input inside the box can violate leave the optimum as it is
            pairs, walls = pairs.take(~_redundant(pairs, J, u_lim)), walls.take(~_redundant(walls, J, u_lim))
            rows = _Rows.concat([pairs, walls, box])
            exact = _project(w_nom, rows) if active_set and project_whole_team(n, rows, w_nom) else None
            if exact is not None:  # certified: no PIQP QP
                (w, active), statuses, largest = exact, [], 0
                info["active_rows"] = len(active)
            else:
                statuses, w, largest = _solve_lazy(w_nom, rows, n, eps, skip_if_safe, active_set)
        else:
            # the reference: PIQP's dense solver on every row at once
            status, w = _solve_filter_qp(
                w_nom, _Rows.concat([pairs, walls, box]), eps, skip_if_safe=False, sparse=False
            )
            statuses, largest = [status], n
        bad = [name for name in statuses if name != piqp.PIQP_SOLVED.name]
        info.update(
            qp=True,
            solver_status=bad[0] if bad else (statuses[0] if statuses else None),
            n_qps=len(statuses),
            largest_qp=largest,
        )
        if w is None:  # one cluster failed: the whole team stops, as with the one QP
            return fallback(f"QP {bad[0]}" if bad else "QP returned non-finite values")
        w = w.reshape(n, 2)
        u = np.einsum("nij,nj->ni", J_inv, w)
        # Rounding (and interior-point slack) sits within ~eps of the box: clip so limit checks pass.
        return np.clip(u, -u_lim, u_lim), info

    # a robot the filter cannot use, or a QP that fails, stops only the robots concerned (mrta.sim.isolation);
    # the clusters of a failed QP are judged with the models' own limits, so not with magnitude_limits
    clusters_of = (
        None
        if limits
        else FilterRows(
            arena,
            safety_radius,
            barrier_gain,
            b_gain,
            boundary_margin,
            cubic,
            pair_radius,
            recovery_speed,
            recovery_gain,
            disturbance_margin,
            margin_band,
            boundary_disturbance,
        )
    )
    return isolating(filter_fn, clusters_of)


def create_robot_filter(
    arena: Arena = Arena(),
    safety_radius: float = SAFETY_RADIUS,
    barrier_gain: float = BARRIER_GAIN,
    boundary_gain: float | None = None,
    boundary_margin: float = ROBOT_DIAMETER / 2,
    cubic: bool = True,
    pair_radius: float = 1.0,
    recovery_speed: float = RECOVERY_SPEED,
    recovery_gain: float = RECOVERY_GAIN,
    disturbance_margin: float | Mapping[str, float] = DISTURBANCE_MARGIN,
    margin_band: float = MARGIN_BAND,
    boundary_disturbance: float | Mapping[str, float] = 0.0,
    pair_tolerance: float = PAIR_TOLERANCE,
    wall_tolerance: float = WALL_TOLERANCE,
    eps: float = 1e-9,
) -> RobotFilterFn:
    """One robot's own barrier filter (the agent's, after whatever sent the command): its input only.

    The reference: agents run mrta.sim.robot_filter.create_robot_filter, the same rows in plain floats with the
    QP solved exactly in closed form (tests/sim/test_robot_filter.py holds the two together).

    Returns `robot_fn(model, x, u_nominal, others=()) -> (u, info)`; `others` holds
    (model_j, x_j, pdot_j) for the robots it hears, pdot_j their measured output-point
    velocity, taken as their velocity over the coming interval. The rows are the team
    filter's (create_safety_filter, same parameters) that involve this robot:

        pair:  -e_ij^T w_i <= a_ij - (-e_ij^T pdot_j) + pair_tolerance    (team row: -e^T (w_i - w_j) <= a_ij)
        wall:  the team filter's own four rows + wall_tolerance

    A command within |u| <= u_max that satisfies every row comes back unchanged, bit for
    bit: the team filter's output, computed from the same states, passes (the tolerances
    cover rounding and the other robots' unknown next velocity), so a lock-step team with
    both filters moves exactly as with the team filter alone. Any other command is
    replaced by the QP's answer, min ||w - w_nom||^2 over these rows and the box; when
    that is infeasible or fails, zero velocity. With the tolerance a pair of robots commanded
    into each other stops about pair_tolerance / recovery_gain inside the safety radius.
    """
    b_gain = 0.4 * barrier_gain if boundary_gain is None else boundary_gain
    spec = _RowSpec(float(recovery_speed), float(recovery_gain), float(margin_band))
    d_of, wall = (
        _per_kind(disturbance_margin, "disturbance_margin"),
        _per_kind(boundary_disturbance, "boundary_disturbance"),
    )
    if not (pair_tolerance >= 0.0 and wall_tolerance >= 0.0):
        raise ValueError("tolerances must be >= 0")

    def robot_fn(model: RobotModel, x, u_nominal, others: Sequence = ()) -> tuple[np.ndarray, dict]:
        info = {"status": "ok", "reason": "", "corrected": False, "n_pairs": 0}
        u = np.asarray(u_nominal, dtype=float)
        x = np.asarray(x, dtype=float)

        def stop(reason: str):
            info.update(status="fallback", reason=reason, corrected=True)
            return np.zeros(2), info

        if u.shape != (2,) or x.shape != (model.n_state,):
            raise ValueError(f"u {u.shape}, x {x.shape} for a {model.kind}")
        if not (np.all(np.isfinite(u)) and np.all(np.isfinite(x))):
            return stop("non-finite state or command")
        models = [model] + [o[0] for o in others]
        xs = [x] + [np.asarray(o[1], dtype=float) for o in others]
        pdot = np.array([np.asarray(o[2], dtype=float) for o in others], dtype=float).reshape(len(others), 2)
        n = len(models)
        u_lim = np.array([m.u_max for m in models], dtype=float).reshape(n, 2)
        d = np.array([d_of(m.kind) for m in models])
        with np.errstate(all="ignore"):
            p, J, c = _output_maps(models, xs)
            Gp, hp = _pair_rows(p, c, J, u_lim, safety_radius, barrier_gain, cubic, pair_radius, d, spec)
            mine = np.any(Gp[:, :2] != 0.0, axis=1)
            Gp, hp = Gp[mine], hp[mine]
            h_pair = hp - Gp[:, 2:] @ pdot.ravel() + pair_tolerance
            Gb, hb = _boundary_rows(
                p[:1],
                c[:1],
                J[:1],
                u_lim[:1],
                arena,
                _wall_margins(boundary_margin, models[:1], xs[:1], p[:1]),
                b_gain,
                cubic,
                np.maximum(d[:1], wall(model.kind)),
                spec,
            )
            # the body rows in u (J^-1 = I): robot 0's side of those it can move
            eye = np.tile(np.eye(2), (n, 1, 1))
            bp, e = _body_blocks(
                models, xs, eye, u_lim, safety_radius, barrier_gain, cubic, pair_radius, d, spec, False, False
            )
            own = (bp.a == 0) & (np.hypot(*bp.ga.T) > FLAT)
            cdot = np.array([np.asarray(o[3], dtype=float) for o in others], dtype=float).reshape(len(others), 2)
            Gc, hc = bp.ga[own], bp.h[own] - np.einsum("rd,rd->r", e[own], cdot[bp.b[own] - 1]) + pair_tolerance
        info["n_pairs"] = len(hp)
        G, h = np.vstack([Gp[:, :2], Gb]), np.concatenate([h_pair, hb + wall_tolerance])
        if not (
            np.all(np.isfinite(G)) and np.all(np.isfinite(h)) and np.all(np.isfinite(Gc)) and np.all(np.isfinite(hc))
        ):
            return stop("non-finite constraint data")
        w_nom = J[0] @ u
        if np.all(np.abs(u) <= u_lim[0]) and np.all(G @ w_nom <= h) and np.all(Gc @ u <= hc):
            return u, info
        if abs(np.linalg.det(J[0])) < 1e-12:
            return stop("singular output map")
        J_inv = np.linalg.inv(J[:1])
        Gu, hu = _box_rows(J_inv, u_lim[:1])
        G, h = np.vstack([G, Gc @ J_inv[0], Gu]), np.concatenate([h, hc, hu])
        status, w = _solve(w_nom, G, h, eps)
        if status != piqp.PIQP_SOLVED or not np.all(np.isfinite(w)):
            return stop(f"QP {status.name}")
        w = _polish(w[None], w_nom[None], _single(np.zeros(len(h), dtype=int), G, h))[0]
        info["corrected"] = True
        return np.clip(J_inv[0] @ w, -u_lim[0], u_lim[0]), info

    return robot_fn
