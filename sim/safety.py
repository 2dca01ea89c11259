"""Robotarium-style barrier-certificate safety filter, applied last to every command.

`create_safety_filter(...)` returns a pure function
`filter_fn(models, states, u_nominal) -> (u_safe, info)` that solves ONE QP in
all robots' inputs (the Robotarium's `rps/utilities/barrier_certificates.py`
style, but with the box limits inside the QP and mixed robot kinds):

    minimise   sum_i ||J_i (u_i - u_nom_i)||^2     p_i' = J_i u_i + c_i, J_i = dp_i/dx g_i, c_i = dp_i/dx f_i
    subject to -2 (p_i - p_j)^T (p_i' - p_j') <= gamma(h_ij),  h_ij = ||p_i - p_j||^2 - r^2
               p_i' pointing at a wall        <= gamma_b(distance to the shrunk wall)
               |u_i| <= u_max_i

It is solved in w_i = J_i u_i (see below) by PIQP. On a failed or non-finite
solve every robot gets zero velocity (Robotarium convention): with f = 0 a
stopped team stays where it is, which is safe.
"""
from __future__ import annotations

from typing import Callable, Mapping, Sequence

import numpy as np
import piqp

from sim.robots import RobotModel
from sim.world import ROBOT_DIAMETER, Arena

SAFETY_RADIUS = 0.17
BARRIER_GAIN = 100.0

FilterFn = Callable[[Sequence[RobotModel], Sequence[np.ndarray], np.ndarray], tuple[np.ndarray, dict]]


def _gamma(h: np.ndarray, gain: float, cubic: bool) -> np.ndarray:
    # The Robotarium's cube: gain*h^3 is negligible far from the boundary (the
    # barrier stays out of the way of the task controller) and flattens as
    # h -> 0, so the allowed approach speed falls smoothly to zero and the Euler
    # step (dt = 0.033) does not overshoot. A linear gain brakes from far away
    # or, with gain*dt > 1, lets one step jump the barrier; it is kept as an
    # option (cubic=False) for small gains.
    return gain * h**3 if cubic else gain * h


def _output_maps(models: Sequence[RobotModel], states: Sequence[np.ndarray]):
    """Per robot: output point p, J = dp/dx g (p' = J u + c) and drift c = dp/dx f."""
    p, J, c = [], [], []
    for m, x in zip(models, states):
        Jp = m.output_jacobian(x)
        p.append(m.output(x))
        J.append(Jp @ m.g(x))
        c.append(Jp @ m.f(x))
    n = len(p)
    return np.array(p).reshape(n, 2), np.array(J).reshape(n, 2, 2), np.array(c).reshape(n, 2)


# The QP variable is w_i = J_i u_i, the input's share of p_i' (J is invertible for
# both kinds: the look-ahead point makes a unicycle act like a single integrator).
# The cost sum ||J_i (u_i - u_nom_i)||^2 is then ||w - w_nom||^2, a well-scaled
# identity even though it weighs a unicycle's omega by only l_p^2 = 0.0025, and
# every constraint is a row G w <= h.

def _pair_rows(p, c, safety_radius, gain, cubic, pair_radius, recovery_speed):
    """Collision rows -e_ij^T (p_i' - p_j') <= gamma(h_ij) / (2 ||e_ij||): a speed along e."""
    n = len(p)
    i, j = np.triu_indices(n, 1)
    e = p[i] - p[j]
    dist = np.sqrt(np.sum(e * e, axis=1))
    keep = dist < pair_radius
    i, j, e, dist = i[keep], j[keep], e[keep], dist[keep]
    safe_d = np.maximum(dist, 1e-9)
    # Coincident points have no direction: push apart along x (any fixed choice works).
    e_hat = np.where(dist[:, None] > 1e-9, e / safe_d[:, None], [1.0, 0.0])
    rhs = _gamma(dist**2 - safety_radius**2, gain, cubic) / (2.0 * safe_d)
    # Already inside the safety radius: ask for a separation speed the robots can
    # actually produce (the plain rows may demand more than u_max allows).
    rhs = np.maximum(rhs, -recovery_speed)
    G = np.zeros((len(i), n, 2))
    rows = np.arange(len(i))
    G[rows, i], G[rows, j] = -e_hat, e_hat
    return G.reshape(len(i), 2 * n), rhs + np.einsum("rd,rd->r", e_hat, c[i] - c[j])


def _boundary_rows(p, c, arena, margin, gain, cubic, recovery_speed):
    """Four rows per robot: p' towards each wall <= gamma_b(distance to the shrunk wall)."""
    n = len(p)
    dists = np.stack([arena.x_max - margin - p[:, 0], p[:, 0] - arena.x_min - margin,
                      arena.y_max - margin - p[:, 1], p[:, 1] - arena.y_min - margin], axis=1)
    normals = np.array([[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, -1.0]])
    G = np.zeros((n, 4, n, 2))
    idx = np.arange(n)
    G[idx, :, idx, :] = normals
    h = np.maximum(_gamma(dists, gain, cubic), -recovery_speed) - c @ normals.T
    return G.reshape(4 * n, 2 * n), h.ravel()


def _box_rows(J_inv, u_lim):
    """|u| <= u_lim as rows in w (u = J^-1 w), each scaled to unit norm."""
    n = len(u_lim)
    rows = np.concatenate([J_inv, -J_inv], axis=1)             # (n, 4, 2)
    norm = np.linalg.norm(rows, axis=2)
    G = np.zeros((n, 4, n, 2))
    idx = np.arange(n)
    G[idx, :, idx, :] = rows / norm[:, :, None]
    h = np.concatenate([u_lim, u_lim], axis=1) / norm
    return G.reshape(4 * n, 2 * n), h.ravel()


def _solve(w_nom: np.ndarray, G: np.ndarray, h: np.ndarray, eps: float):
    n = w_nom.size
    if G.shape != (h.size, n) or w_nom.shape != (n,):
        raise ValueError(f"safety QP shapes: w {w_nom.shape}, G {G.shape}, h {h.shape}")
    solver = piqp.DenseSolver()  # fresh per call: no warm-start state, so the filter stays pure
    solver.settings.verbose = False
    solver.settings.eps_abs = eps
    solver.settings.eps_rel = eps
    solver.setup(np.asfortranarray(2.0 * np.eye(n)), -2.0 * w_nom, None, None,
                 np.asfortranarray(G), None, h.astype(float))
    status = solver.solve()
    return status, np.array(solver.result.x, copy=True)  # result.x is reused by the next solve


def _polish(w: np.ndarray, w_nom: np.ndarray, G: np.ndarray, h: np.ndarray,
            tol: float = 1e-3, rounds: int = 3) -> np.ndarray:
    """Re-solve exactly on the active set the interior-point answer points to.

    A saturated nominal command sits exactly on its limit with a zero
    multiplier; interior-point methods stop ~sqrt(gap) ~ 1e-5 short of such
    degenerate rows. Guess the active rows (generously), solve their equality QP
    in closed form, drop rows with negative multipliers and retry. An answer
    that is feasible with mu >= 0 satisfies the KKT conditions, so it is the
    exact optimum; if none is found PIQP's answer stands.
    """
    act = G @ w >= h - tol
    for _ in range(rounds):
        if not act.any():
            return w
        Ga = G[act]
        # min ||w - w_nom||^2 s.t. Ga w = h_a  ->  w = w_nom - Ga^T mu / 2
        mu = 2.0 * np.linalg.lstsq(Ga @ Ga.T, Ga @ w_nom - h[act], rcond=None)[0]
        wp = w_nom - Ga.T @ mu / 2.0
        if np.all(mu >= -1e-9):
            return wp if np.all(G @ wp <= h + 1e-10) else w
        act[np.flatnonzero(act)[mu < -1e-9]] = False
    return w


def create_safety_filter(arena: Arena = Arena(), safety_radius: float = SAFETY_RADIUS,
                         barrier_gain: float = BARRIER_GAIN, boundary_gain: float | None = None,
                         boundary_margin: float = ROBOT_DIAMETER / 2,
                         magnitude_limits: Mapping[str, Sequence[float]] | None = None,
                         cubic: bool = True, pair_radius: float = 1.0,
                         recovery_speed: float = 0.05, skip_if_safe: bool = True,
                         eps: float = 1e-9) -> FilterFn:
    """Build the filter. boundary_gain defaults to 0.4 * barrier_gain (Robotarium).

    magnitude_limits: per robot kind, |u| bounds replacing the model's u_max.
    recovery_speed: the largest separation speed (m/s) demanded from a robot
    that is already inside a barrier; np.inf gives the plain Robotarium rows.
    skip_if_safe: return u_nominal untouched, without solving, when it already
    satisfies every row (it is then the QP's unique optimum anyway).
    """
    b_gain = 0.4 * barrier_gain if boundary_gain is None else boundary_gain
    limits = {k: np.asarray(v, dtype=float) for k, v in (magnitude_limits or {}).items()}

    def filter_fn(models: Sequence[RobotModel], states: Sequence[np.ndarray],
                  u_nominal: np.ndarray) -> tuple[np.ndarray, dict]:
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
        if not (np.all(np.isfinite(u_nom)) and all(np.all(np.isfinite(x)) for x in xs)):
            return fallback("non-finite state or command")
        u_lim = np.array([limits.get(m.kind, m.u_max) for m in models], dtype=float).reshape(n, 2)
        with np.errstate(all="ignore"):  # overflow shows up as non-finite rows below
            p, J, c = _output_maps(models, xs)
            Gp, hp = _pair_rows(p, c, safety_radius, barrier_gain, cubic, pair_radius, recovery_speed)
            Gb, hb = _boundary_rows(p, c, arena, boundary_margin, b_gain, cubic, recovery_speed)
        info["n_pairs"] = len(hp)
        G_cbf, h_cbf = np.vstack([Gp, Gb]), np.concatenate([hp, hb])
        if not (np.all(np.isfinite(G_cbf)) and np.all(np.isfinite(h_cbf)) and np.all(u_lim >= 0)):
            return fallback("non-finite constraint data")
        w_nom = np.einsum("nij,nj->ni", J, u_nom).ravel()
        if skip_if_safe and np.all(np.abs(u_nom) <= u_lim) and np.all(G_cbf @ w_nom <= h_cbf):
            return u_nom.copy(), info

        if np.any(np.abs(np.linalg.det(J)) < 1e-12):
            return fallback("singular output map")
        J_inv = np.linalg.inv(J)
        Gu, hu = _box_rows(J_inv, u_lim)
        G, h = np.vstack([G_cbf, Gu]), np.concatenate([h_cbf, hu])
        status, w = _solve(w_nom, G, h, eps)
        info.update(qp=True, solver_status=status.name)
        if status != piqp.PIQP_SOLVED:
            return fallback(f"QP {status.name}")
        if not np.all(np.isfinite(w)):
            return fallback("QP returned non-finite values")
        w = _polish(w, w_nom, G, h).reshape(n, 2)
        u = np.einsum("nij,nj->ni", J_inv, w)
        # Rounding (and interior-point slack) sits within ~eps of the box: clip so limit checks pass.
        return np.clip(u, -u_lim, u_lim), info

    return filter_fn
