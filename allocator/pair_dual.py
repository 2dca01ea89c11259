"""A pair QP's Lagrangian dual value and the scalar helpers the compiled pair engine shares.

The dual value q(lambda, mu) of `robot_qp`'s QP, for any task-row multipliers lambda >= 0 and priority-row
multipliers mu >= 0, is a lower bound on the pair's cost in closed form (the Lagrangian separates over u
and each slack on their boxes): the native engine's points are accepted when their cost is within
CERT_ABS + CERT_REL |cost| of it (docs/method.md sec. 11.2).

`error_model="numpy"` keeps IEEE division (a singular pattern gives inf/nan and is not certified);
`cache=True` keeps the machine code, so only the first import on a machine compiles.
"""

from __future__ import annotations

import numpy as np
from numba import njit

CERT_ABS = 1e-12  # duality-gap acceptance, absolute ...
CERT_REL = 1e-10  # ... plus relative to the pair's cost

_jit = njit(cache=True, error_model="numpy", nogil=True)


@_jit
def fmax(a: float, b: float) -> float:
    """np.maximum on scalars: a nan in either gives nan."""
    return a if a > b or a != a else b


@_jit
def fmin(a: float, b: float) -> float:
    """np.minimum on scalars: a nan in either gives nan."""
    return a if a < b or a != a else b


@_jit
def clip(x: float, lo: float, hi: float) -> float:
    return fmin(fmax(x, lo), hi)


@_jit
def gap_closes(upper: float, q: float) -> bool:
    """Whether a feasible point's cost `upper` is proven optimal by the dual value q."""
    return upper - q <= CERT_ABS + CERT_REL * abs(upper)


@_jit
def dual_value(
    g: np.ndarray,
    r: np.ndarray,
    w: np.ndarray,
    um0: float,
    um1: float,
    m: int,
    lam: np.ndarray,
    mu: np.ndarray,
    sum_mu: float,
    kappa: float,
    dmax: float,
) -> float:
    """q(lambda, mu) = min over the boxes of the Lagrangian: a lower bound on the pair's cost for any lambda, mu >= 0."""
    v0 = v1 = vr = 0.0  # sum_n lambda_n (g0, g1, r)_n
    for n in range(r.shape[0]):
        v0 += lam[n] * g[n, 0]
        v1 += lam[n] * g[n, 1]
        vr += lam[n] * r[n]
    x0 = clip(0.5 * v0, -um0, um0)
    x1 = clip(0.5 * v1, -um1, um1)
    val = vr + x0 * x0 + x1 * x1 - v0 * x0 - v1 * x1
    for n in range(r.shape[0]):
        c = lam[n] - kappa * sum_mu if n == m else lam[n] + mu[n]  # the top slack: the caller's pull
        if w[n] > 0:
            x = clip(c / (2.0 * w[n]), 0.0, dmax)
            val += w[n] * x * x - c * x
        else:
            val -= fmax(c, 0.0) * dmax
    return float(val)


@_jit
def nan_to_floor(q: float) -> float:
    """A dual value as a lower bound: nan (a singular pattern's multipliers) bounds nothing."""
    return -np.inf if q != q else q
