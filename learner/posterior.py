"""The GP posterior as plain arrays: the mean, std and Psi box of a fitted model at query states, fast.

Prediction does not go through scikit-learn (its predict() is too slow for the whole team every step): scaled
features, alpha = K^-1 y and L^-1 in a few vectorised numpy operations, O(n^2) per state, so the buffer
capacity n sets the cost; Psi of one state is one compiled pass (numba, `_psi_one`), equal to numpy's to
rounding (tested). The figures: docs/performance.md sec. 5.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache
from itertools import product

import numpy as np
from numba import njit
from scipy.linalg import solve_triangular

# Compiled once per machine (the code cached next to this file); IEEE division and NaN as numpy's.
_jit = njit(cache=True, error_model="numpy", nogil=True)


@lru_cache(maxsize=8)
def corner_signs(n: int) -> np.ndarray:
    """(2^n, n) array of +-1; row j is corner j (itertools.product order, dim 0 slowest)."""
    s = np.array(list(product((-1.0, 1.0), repeat=n)))
    s.setflags(write=False)
    return s


def box_corners(mu: np.ndarray, sigma: np.ndarray, k_c: float, d_max: float) -> np.ndarray:
    """Psi: the 2^n corners of mu +- k_c sigma, clipped element-wise to [-d_max, d_max].

    mu, sigma: (..., n) -> (..., 2^n, n). Clipping the corners is the same as
    intersecting the box with the cube |d|_inf <= d_max (or projecting onto it when
    they do not meet), so the hull of the clipped corners is still a box.
    """
    mu, sigma = np.asarray(mu, float), np.asarray(sigma, float)
    c = mu[..., None, :] + (k_c * sigma)[..., None, :] * corner_signs(mu.shape[-1])
    out: np.ndarray = np.clip(c, -d_max, d_max)
    return out


@dataclass(frozen=True)
class Posterior:
    """Plain arrays for fast prediction, D = state dims, n = samples, F = features."""

    inv_ls: np.ndarray  # (D, 1, F) 1 / length scales
    XsT: np.ndarray  # (D, F, n) training features * inv_ls, transposed
    logk0: np.ndarray  # (D, 1, n) log(amp) - |scaled training feature|^2 / 2
    amp: np.ndarray  # (D, 1) signal variance
    noise: np.ndarray  # (D, 1) label-noise variance
    A: np.ndarray  # (D, n, n+1) [alpha | (L^-1)^T], alpha = K^-1 y, L = chol(K)


def posterior_from_fit(Z: np.ndarray, theta: np.ndarray, L: np.ndarray, alpha: np.ndarray) -> Posterior:
    """Pack a fitted GP; Z (n, F), theta (D, F+2), L (D, n, n), alpha (D, n)."""
    n, F = Z.shape
    hp = np.exp(theta)
    inv_ls = 1.0 / hp[:, 1 : F + 1]
    Xs = Z[None] * inv_ls[:, None, :]  # (D, n, F)
    LinvT = np.stack([solve_triangular(Ld, np.eye(n), lower=True).T for Ld in L])
    return Posterior(
        inv_ls=inv_ls[:, None, :],
        XsT=np.ascontiguousarray(Xs.transpose(0, 2, 1)),
        logk0=(np.log(hp[:, 0])[:, None] - 0.5 * (Xs * Xs).sum(-1))[:, None, :],
        amp=hp[:, :1],
        noise=hp[:, F + 1 :],
        A=np.concatenate([alpha[:, :, None], LinvT], axis=2),
    )


def posterior_mean_std(post: Posterior, Z: np.ndarray, include_noise: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """Mean and std (B, D) at query features Z (B, F), all dims at once.

    Same formulas as sklearn's predict(return_std=True): mean = k*^T alpha,
    var = k(x,x) - |L^-1 k*|^2 (+ noise if include_noise; sklearn includes it, as its
    WhiteKernel is part of k(x,x)). Two matmuls: the squared distance expanded as
    |z|^2 + |x|^2 - 2 z.x (cancellation error ~1e-13 at arena scale, far below the
    1e-8 we test), then [mean | v] = k* [alpha | L^-T] in one pass over the
    (n, n) factor, which is what bounds the cost: it is read once per dim per call.
    """
    Zs = Z[None, :, :] * post.inv_ls  # (D, B, F)
    k = np.exp(np.matmul(Zs, post.XsT) - 0.5 * (Zs * Zs).sum(-1)[:, :, None] + post.logk0)
    mv = np.matmul(k, post.A)  # (D, B, n+1)
    v = mv[:, :, 1:]
    var = post.amp - (v * v).sum(-1)
    if include_noise:
        var = var + post.noise
    return mv[:, :, 0].T, np.sqrt(np.maximum(var, 0.0)).T


@_jit
def _psi_one(
    z: np.ndarray,
    inv_ls: np.ndarray,
    XsT: np.ndarray,
    logk0: np.ndarray,
    amp: np.ndarray,
    noise: np.ndarray,
    A: np.ndarray,
    include_noise: bool,
    k_c: float,
    d_max: float,
    signs: np.ndarray,
) -> np.ndarray:
    """psi of one state (features z (F,)): posterior_mean_std and box_corners in one compiled pass.

    The same formulas as the batched numpy path, loop by loop (k* = exp(z_s . x_s - |z_s|^2 / 2 + logk0),
    [mean | v] = k* [alpha | L^-T] row by row, var = amp - |v|^2 (+ noise), the corners clipped); sums in
    another order, so equal to it at rounding level (tested). One state is what the allocator asks for
    every robot every step; numpy's per-call cost was most of its time there.
    """
    D, F, n = XsT.shape
    V = signs.shape[0]
    out = np.empty((V, D))
    k = np.empty(n)
    zs = np.empty(F)
    mv = np.empty(n + 1)
    for d in range(D):
        zz = 0.0
        for f in range(F):
            zs[f] = z[f] * inv_ls[d, 0, f]
            zz += zs[f] * zs[f]
        for j in range(n):
            acc = 0.0
            for f in range(F):
                acc += zs[f] * XsT[d, f, j]
            k[j] = math.exp(acc - 0.5 * zz + logk0[d, 0, j])
        mv[:] = 0.0
        for j in range(n):  # the full rows: skipping L^-T's zeros (upper triangular) defeats vectorization
            kj = k[j]
            for c in range(n + 1):
                mv[c] += kj * A[d, j, c]
        vv = 0.0
        for c in range(1, n + 1):
            vv += mv[c] * mv[c]
        var = amp[d, 0] - vv
        if include_noise:
            var = var + noise[d, 0]
        half = k_c * math.sqrt(var if var > 0.0 else 0.0)
        for i in range(V):
            c = mv[0] + half * signs[i, d]
            out[i, d] = -d_max if c < -d_max else (d_max if c > d_max else c)  # np.clip (NaN stays NaN)
    return out
