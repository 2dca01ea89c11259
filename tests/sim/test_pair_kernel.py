"""The compiled pair rows (mrta.sim.pair_kernel) against the numpy expressions they replace, bit for bit.

`reference_pair_blocks` is the team filter's numpy pair rows as they were written before the kernel (one array
operation over all pairs at a time); the kernel must give the same rows, in the same order, to the last bit,
on wide seeded families: crowded and spread teams, both kinds, drift, per-robot margins, with and without
body radii, cubic and linear barriers, an infinite recovery speed, coincident and far-apart points.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mrta.sim import pair_kernel
from mrta.sim.filter_rows import BODY_SLACK, FLAT, SUPPORT_SLACK
from mrta.sim.team_rows import RowSpec, boundary_blocks, pair_blocks
from mrta.sim.world import Arena, upper_pairs


def _gamma(h, gain, cubic):
    return gain * h**3 if cubic else gain * h


def _allowed(barrier, clearance, margin, drift, support, spec):
    allowed = np.where(clearance < 0.0, np.minimum(barrier, spec.recovery_gain * clearance), barrier)
    allowed = np.maximum(allowed, -spec.recovery_speed)
    allowed = allowed - margin * np.clip(1.0 - clearance / spec.band, 0.0, 1.0) + drift
    if np.isfinite(spec.recovery_speed):
        allowed = np.maximum(allowed, -(1.0 - SUPPORT_SLACK) * support)
    return allowed


def _support(J, u_lim, n_hat):
    return np.sum(np.abs(np.einsum("rdk,rd->rk", J, n_hat)) * u_lim, axis=1)


def reference_pair_blocks(p, c, J, u_lim, safety_radius, gain, cubic, pair_radius, margin, spec, drop, radii=None):
    """(i, j, e_hat, rhs) by whole-array numpy operations."""
    i, j = upper_pairs(len(p))
    ex, ey = p[i, 0] - p[j, 0], p[i, 1] - p[j, 1]
    dist = np.sqrt(ex * ex + ey * ey)
    keep = np.flatnonzero(dist < pair_radius)
    i, j, dist = i[keep], j[keep], dist[keep]
    r = safety_radius if radii is None else (radii[i] + radii[j]) + safety_radius
    if drop:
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
    e_hat = np.where(dist[:, None] > 1e-9, e / safe_d[:, None], [1.0, 0.0])
    barrier = _gamma(dist**2 - r**2, gain, cubic) / (2.0 * safe_d)
    support = _support(J[i], u_lim[i], e_hat) + _support(J[j], u_lim[j], e_hat)
    drift = np.einsum("rd,rd->r", e_hat, c[i] - c[j])
    return i, j, e_hat, _allowed(barrier, dist - r, margin[i] + margin[j], drift, support, spec)


def _case(seed):
    rng = np.random.default_rng(seed)
    n = int(rng.integers(0, 40))
    spread = rng.choice([0.05, 0.3, 1.5])
    p = rng.uniform(-spread, spread, (n, 2)) * [1.6, 1.0]
    if n > 3 and rng.random() < 0.3:
        p[1] = p[0]  # coincident points
    J = rng.normal(0.0, 1.0, (n, 2, 2)) * rng.choice([0.05, 1.0])
    c = rng.normal(0.0, 0.02, (n, 2)) if rng.random() < 0.5 else np.zeros((n, 2))
    u_lim = rng.uniform(0.05, 2.0, (n, 2))
    margin = rng.uniform(0.0, 0.1, n)
    radii = rng.uniform(0.0, 0.1, n) if rng.random() < 0.5 else None
    spec = RowSpec(rng.choice([0.15, np.inf]), float(rng.choice([0.0, 5.0])), float(rng.choice([1e-6, 0.08, np.inf])))
    args = (
        p,
        c,
        J,
        u_lim,
        float(rng.choice([0.17, 0.03, 0.3])),
        float(rng.choice([100.0, 1.0])),
        bool(rng.random() < 0.7),
    )
    return args + (float(rng.choice([1.0, 0.4])), margin, spec, bool(rng.random() < 0.7)), radii


@settings(max_examples=300, deadline=None)
@given(st.integers(0, 2**32 - 1))
def test_the_compiled_pair_rows_are_the_numpy_rows_bit_for_bit(seed):
    args, radii = _case(seed)
    i, j, e_hat, rhs = reference_pair_blocks(*args, radii=radii)
    rows = pair_blocks(*args, radii=radii)
    np.testing.assert_array_equal(rows.a, i)
    np.testing.assert_array_equal(rows.b, j)
    np.testing.assert_array_equal(rows.gb, e_hat)
    np.testing.assert_array_equal(rows.ga, -e_hat)
    np.testing.assert_array_equal(rows.h, rhs)  # NaN where the reference has NaN, too
    assert np.array_equal(np.signbit(rows.h), np.signbit(rhs))  # and zeros of the same sign


@pytest.mark.parametrize("drop", [False, True])
def test_pairs_beyond_the_radius_or_too_far_to_bind_get_no_row(drop):
    """Three robots in a line 0.5 m apart, pair radius 0.6: the two end robots (1 m apart) get no row; the
    neighbours get one each unless dropped as too far to bind (a slow robot: reach 0.01 m/s)."""
    p = np.array([[0.0, 0.0], [0.5, 0.0], [1.0, 0.0]])
    J, c, u_lim = np.tile(np.eye(2), (3, 1, 1)), np.zeros((3, 2)), np.full((3, 2), 0.01)
    rows = pair_blocks(p, c, J, u_lim, 0.17, 100.0, True, 0.6, np.zeros(3), RowSpec(0.15, 5.0, 0.08), drop)
    assert (list(rows.a), list(rows.b)) == (([], []) if drop else ([0, 1], [1, 2]))


def reference_body_rows(i, j, e_hat, rhs, K, J_inv, radii, off, safety_radius, unit):
    """team_rows.body_blocks' rows from the centres' pair rows, by whole-array numpy operations."""
    cover = ~(safety_radius >= ((radii[i] + radii[j]) + BODY_SLACK + off[i]) + off[j])
    i, j, e_hat, rhs = i[cover], j[cover], e_hat[cover], rhs[cover]
    ga, gb = (np.einsum("rd,rdk->rk", g, K[r]) for g, r in ((-e_hat, i), (e_hat, j)))
    keep = (np.hypot(ga[:, 0], ga[:, 1]) > FLAT) | (np.hypot(gb[:, 0], gb[:, 1]) > FLAT)
    ga, gb = (np.einsum("rk,rkd->rd", g, J_inv[r]) for g, r in ((ga, i), (gb, j)))
    h = rhs
    if unit:
        norm = np.sqrt(np.sum(ga * ga, axis=1) + np.sum(gb * gb, axis=1))
        with np.errstate(all="ignore"):
            ga, gb, h = ga / norm[:, None], gb / norm[:, None], rhs / norm
    return i[keep], ga[keep], j[keep], gb[keep], h[keep], e_hat[keep]


@settings(max_examples=300, deadline=None)
@given(st.integers(0, 2**32 - 1))
def test_the_compiled_body_rows_are_the_numpy_rows_bit_for_bit(seed):
    """Random centres' pair rows, centre maps (some that no input moves: K = 0) and inverses, radii and offsets
    (some pairs covered by their pair row)."""
    rng = np.random.default_rng(seed)
    n, R = int(rng.integers(1, 30)), int(rng.integers(0, 60))
    i, j = np.sort(rng.integers(0, n, (2, R)), axis=0)
    e_hat = rng.normal(0.0, 1.0, (R, 2))
    e_hat /= np.hypot(e_hat[:, :1], e_hat[:, 1:])
    rhs = rng.normal(0.0, 0.2, R)
    K = rng.normal(0.0, 1.0, (n, 2, 2)) * (rng.random((n, 1, 1)) < 0.8)
    J_inv = rng.normal(0.0, 3.0, (n, 2, 2))
    radii, off = rng.uniform(0.0, 0.08, n), rng.uniform(0.0, 0.06, n)
    safety_radius, unit = float(rng.choice([0.17, 0.3])), bool(rng.random() < 0.7)
    want = reference_body_rows(i, j, e_hat, rhs, K, J_inv, radii, off, safety_radius, unit)
    got = pair_kernel.body_rows(i, j, e_hat, rhs, K, J_inv, radii, off, safety_radius, BODY_SLACK, FLAT, unit)
    for w, g in zip(want, got):
        np.testing.assert_array_equal(g, w)
        assert np.array_equal(np.signbit(g), np.signbit(w))


_NORMALS = np.array([[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, -1.0]])


def reference_wall_rhs(p, c, J, u_lim, arena, inside, gain, cubic, margin, spec):
    """team_rows.boundary_blocks' right-hand sides by whole-array numpy operations."""
    dists = np.stack(
        [
            arena.x_max - inside - p[:, 0],
            p[:, 0] - arena.x_min - inside,
            arena.y_max - inside - p[:, 1],
            p[:, 1] - arena.y_min - inside,
        ],
        axis=1,
    )
    support = np.einsum("ndk,nk->nd", np.abs(J), u_lim)[:, [0, 0, 1, 1]]
    return _allowed(_gamma(dists, gain, cubic), dists, margin[:, None], -c @ _NORMALS.T, support, spec).ravel()


@settings(max_examples=300, deadline=None)
@given(st.integers(0, 2**32 - 1))
def test_the_compiled_wall_rows_are_the_numpy_rows_bit_for_bit(seed):
    """Robots inside, on and beyond the walls; zero drift (both kinds' drift is zero: its sign of zero too),
    drift with signed zeros, and random drift."""
    rng = np.random.default_rng(seed)
    n = int(rng.integers(0, 30))
    p = rng.uniform([-1.8, -1.2], [1.8, 1.2], (n, 2))
    c = rng.choice([np.zeros((n, 2)), -np.zeros((n, 2)), rng.normal(0.0, 0.05, (n, 2))])
    J, u_lim = rng.normal(0.0, 1.0, (n, 2, 2)), rng.uniform(0.05, 2.0, (n, 2))
    inside, margin = rng.uniform(0.0, 0.2, n), rng.uniform(0.0, 0.2, n)
    spec = RowSpec(rng.choice([0.15, np.inf]), float(rng.choice([0.0, 5.0])), float(rng.choice([1e-6, 0.08])))
    gain, cubic = float(rng.choice([40.0, 1.0])), bool(rng.random() < 0.7)
    want = reference_wall_rhs(p, c, J, u_lim, Arena(), inside, gain, cubic, margin, spec)
    rows = boundary_blocks(p, c, J, u_lim, Arena(), inside, gain, cubic, margin, spec)
    np.testing.assert_array_equal(rows.h, want)
    assert np.array_equal(np.signbit(rows.h), np.signbit(want))
    np.testing.assert_array_equal(rows.ga, np.tile(_NORMALS, (n, 1)))
