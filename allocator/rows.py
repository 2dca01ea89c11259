"""Task CBF rows: from robot states, go-to-goal tasks and an optional Psi to (Lg, r).

A go-to-goal task j is h_j(x) = -||p(x) - goal_j||^2 on the robot's output
point p. The MIQP's input is the output point's velocity w (sim/robots.py),
so p' = J_p f(x) + w and its row is  Lg_j . w + delta_j >= r_j  with
    Lg_j = grad_p h_j,
    r_j  = -grad_p h_j . J_p f(x) - gamma(h_j(x)) [- min_k grad_x h_j(x)^T psi_k   (robust, eq. (12))],
psi_k being the learned disturbance's hull vertices in state space.
The minimum over the convex hull co{psi_k} is attained at a vertex, so it is a
min over the given points.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sim.robots import RobotModel


@dataclass(frozen=True)
class Gamma:
    """Extended class-K function: 'linear' k*h, or 'cuberoot' k*sign(h)|h|^(1/3) (reference code)."""

    kind: str = "linear"
    gain: float = 1.0

    def __post_init__(self):
        if self.kind not in ("linear", "cuberoot"):
            raise ValueError(f"gamma.kind must be 'linear' or 'cuberoot', not {self.kind!r}")
        if not (np.isfinite(self.gain) and self.gain > 0):
            raise ValueError(f"gamma.gain must be a positive number, not {self.gain!r}")

    def __call__(self, h):
        h = np.asarray(h, dtype=float)
        if self.kind == "linear":
            return self.gain * h
        return self.gain * np.cbrt(h)


def task_values(model: RobotModel, x: np.ndarray, goals: np.ndarray):
    """h (M,), grad_p h (M, 2) and grad_x h (M, n) of every go-to-goal task at state x."""
    p = model.output(x)
    diff = p[None, :] - goals  # (M, 2)
    h = -np.sum(diff**2, axis=1)
    grad_p = -2.0 * diff
    grad_x = grad_p @ model.output_jacobian(x)  # chain rule through p(x)
    return h, grad_p, grad_x


def energies(model: RobotModel, x: np.ndarray, goals: np.ndarray) -> np.ndarray:
    """V_j = ||p - goal_j||^2 = -h_j for every task."""
    return -task_values(model, x, goals)[0]


def worst_disturbance_term(grad_x: np.ndarray, psi: np.ndarray | None) -> np.ndarray:
    """min_k grad h_j^T psi_k for every task j (0 without a disturbance model)."""
    if psi is None or len(psi) == 0:
        return np.zeros(grad_x.shape[0])
    return np.min(grad_x @ np.asarray(psi, dtype=float).T, axis=1)


def robot_rows(model: RobotModel, x: np.ndarray, goals: np.ndarray, gamma: Gamma,
               psi: np.ndarray | None = None):
    """(Lg (M, 2), r (M,)) for one robot in output-velocity space; psi (p, n) gives the robust rows (eq. (12))."""
    h, grad_p, grad_x = task_values(model, x, goals)
    Lf = grad_x @ model.f(x)
    r = -Lf - gamma(h) - worst_disturbance_term(grad_x, psi)
    return grad_p, r


def team_rows(models, states, goals: np.ndarray, gamma: Gamma, psis=None):
    """Stacked rows for the team: Lg (N, M, 2), r (N, M)."""
    psis = psis if psis is not None else [None] * len(models)
    rows = [robot_rows(m, x, goals, gamma, p) for m, x, p in zip(models, states, psis)]
    return np.array([Lg for Lg, _ in rows]), np.array([r for _, r in rows])
