"""Nominal robot models: x' = f(x) + g(x) u, with a 2-D output point p(x).

Every robot type here has a 2-D input and a 2-D output point on which the task
CBFs are written. The allocator commands every robot the same way, as a
velocity w of its output point (|w_k| <= output_speed_limit per axis, the
reference code's u_max); each body maps w to its native input, as the
Robotarium's si_to_uni mapping does, and the safety filter enforces the
body's own limits. That keeps the MIQP's cost ||w||^2 and
its limits in metres per second for every robot type. These are pure functions of arrays: the allocator uses them
to build CBF rows, the world uses them to integrate, the learner to form its
labels y = xdot - f(x) - g(x) u. Constants are the Robotarium's (DESIGN.md sec. 1).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Unicycle:
    """Differential-drive ground robot, state [x, y, theta], input [v, omega].

    Controlled through the look-ahead point p = [x + l_p cos(theta), y + l_p sin(theta)],
    so p' = R(theta) diag(1, l_p) u: the map from u to p' is invertible, which is
    what lets a CBF on p act like one on a single integrator.
    """

    l_p: float = 0.05
    v_max: float = 0.2
    omega_max: float = 3.6
    kind: str = "unicycle"

    n_state = 3

    @property
    def u_max(self) -> np.ndarray:
        return np.array([self.v_max, self.omega_max])

    def f(self, x: np.ndarray) -> np.ndarray:
        return np.zeros(3)

    def g(self, x: np.ndarray) -> np.ndarray:
        c, s = np.cos(x[2]), np.sin(x[2])
        return np.array([[c, 0.0], [s, 0.0], [0.0, 1.0]])

    def output(self, x: np.ndarray) -> np.ndarray:
        return np.array([x[0] + self.l_p * np.cos(x[2]), x[1] + self.l_p * np.sin(x[2])])

    def output_jacobian(self, x: np.ndarray) -> np.ndarray:
        """d p / d x, shape (2, 3)."""
        c, s = np.cos(x[2]), np.sin(x[2])
        return np.array([[1.0, 0.0, -self.l_p * s], [0.0, 1.0, self.l_p * c]])

    def state_from_output(self, p: np.ndarray, theta: float) -> np.ndarray:
        return np.array([p[0] - self.l_p * np.cos(theta), p[1] - self.l_p * np.sin(theta), theta])

    @property
    def output_speed_limit(self) -> float:
        # The reference code's u_max on the output point's velocity. A diagonal or
        # sideways w can ask for more than v_max or omega_max; the safety filter,
        # applied last, projects every command onto the body's own limits.
        return self.v_max

    def input_from_output_velocity(self, x: np.ndarray, w: np.ndarray) -> np.ndarray:
        """u = diag(1, 1/l_p) R(theta)^T w, the inverse of p' = R(theta) diag(1, l_p) u."""
        c, s = np.cos(x[2]), np.sin(x[2])
        return np.array([c * w[0] + s * w[1], (-s * w[0] + c * w[1]) / self.l_p])


@dataclass(frozen=True)
class SingleIntegrator:
    """The paper's "simulated quadcopter": planar p' = u, |u| <= u_max element-wise."""

    speed_max: float = 0.2
    kind: str = "single_integrator"

    n_state = 2

    @property
    def u_max(self) -> np.ndarray:
        return np.array([self.speed_max, self.speed_max])

    def f(self, x: np.ndarray) -> np.ndarray:
        return np.zeros(2)

    def g(self, x: np.ndarray) -> np.ndarray:
        return np.eye(2)

    def output(self, x: np.ndarray) -> np.ndarray:
        return np.array(x[:2], dtype=float)

    def output_jacobian(self, x: np.ndarray) -> np.ndarray:
        return np.eye(2)

    def state_from_output(self, p: np.ndarray, theta: float = 0.0) -> np.ndarray:
        return np.array(p[:2], dtype=float)

    @property
    def output_speed_limit(self) -> float:
        return self.speed_max

    def input_from_output_velocity(self, x: np.ndarray, w: np.ndarray) -> np.ndarray:
        return np.array(w[:2], dtype=float)


RobotModel = Unicycle | SingleIntegrator

ROBOT_KINDS = {"unicycle": Unicycle, "single_integrator": SingleIntegrator}


def nominal_step(model: RobotModel, x: np.ndarray, u: np.ndarray, dt: float) -> np.ndarray:
    """One explicit Euler step of the nominal model (the paper's eq. for x_sim)."""
    return x + (model.f(x) + model.g(x) @ u) * dt
