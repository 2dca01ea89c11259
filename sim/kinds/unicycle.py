"""The ground robot: a differential-drive unicycle steered through its look-ahead point.

State [x, y, theta], input [v, omega]. Output point p = [x + l_p cos(theta), y + l_p sin(theta)],
so p' = R(theta) diag(1, l_p) u: the map from u to p' is invertible, which is what
lets a CBF on p act like one on a single integrator (the Robotarium's si_to_uni).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import ClassVar

from mrta.sim.kinds.base import KindStyle
from mrta.sim.lazy import np
from mrta.sim.robotarium import LOOK_AHEAD, OMEGA_MAX, ROBOT_RADIUS, V_MAX

# The most a ground robot of this arena's scale can do: the top of what a body may announce (a TurtleBot3
# Waffle's 0.26 m/s and a Burger's 2.84 rad/s fit).
V_MAX_TOP = 0.3  # m/s
OMEGA_MAX_TOP = 6.0  # rad/s


@dataclass(frozen=True)
class Unicycle:
    """Differential-drive ground robot, state [x, y, theta], input [v, omega] (Robotarium limits)."""

    l_p: float = LOOK_AHEAD  # m, look-ahead distance of the output point
    v_max: float = V_MAX  # m/s, |v| limit
    omega_max: float = OMEGA_MAX  # rad/s, |omega| limit

    kind: ClassVar[str] = "unicycle"
    n_state: ClassVar[int] = 3
    heading_index: ClassVar[int | None] = 2
    on_ground: ClassVar[bool] = True
    n_features: ClassVar[int] = 4
    input_names: ClassVar[tuple[str, ...]] = ("v", "omega")
    twist_fields: ClassVar[tuple[str, ...]] = ("linear.x", "angular.z")  # [v, omega]
    style: ClassVar[KindStyle] = KindStyle("ground robot", "-", ROBOT_RADIUS, heading_arrow=True)
    # what a body may announce (mrta.sim.kinds.make_model): l_p within a factor 4 of the default (a
    # tiny one makes the output map singular), limits from a twentieth of the default to the physical top
    param_range: ClassVar[dict[str, tuple[float, float]]] = {
        "l_p": (LOOK_AHEAD / 4, LOOK_AHEAD * 4),
        "v_max": (V_MAX / 20, V_MAX_TOP),
        "omega_max": (OMEGA_MAX / 20, OMEGA_MAX_TOP),
    }
    body_radius: ClassVar[float] = ROBOT_RADIUS  # m, the GRITSbot's

    @property
    def u_max(self) -> np.ndarray:
        """|u| limits [v_max (m/s), omega_max (rad/s)], shape (2,)."""
        return np.array([self.v_max, self.omega_max])

    def f(self, x: np.ndarray) -> np.ndarray:
        """Drift f(x), shape (3,): zero (a unicycle does not move by itself)."""
        return np.zeros(3)

    def g(self, x: np.ndarray) -> np.ndarray:
        """Input matrix g(x), shape (3, 2): x' = g(x) [v, omega] at state x = [x, y, theta]."""
        c, s = np.cos(x[2]), np.sin(x[2])
        return np.array([[c, 0.0], [s, 0.0], [0.0, 1.0]])

    def output(self, x: np.ndarray) -> np.ndarray:
        """The output point p(x) = [x + l_p cos(theta), y + l_p sin(theta)], m, shape (2,)."""
        return np.array([x[0] + self.l_p * np.cos(x[2]), x[1] + self.l_p * np.sin(x[2])])

    def output_jacobian(self, x: np.ndarray) -> np.ndarray:
        """d p / d x, shape (2, 3)."""
        c, s = np.cos(x[2]), np.sin(x[2])
        return np.array([[1.0, 0.0, -self.l_p * s], [0.0, 1.0, self.l_p * c]])

    def state_from_output(self, p: np.ndarray, theta: float = 0.0) -> np.ndarray:
        """The state (3,) whose output point is p (m) at heading theta (rad)."""
        return np.array([p[0] - self.l_p * np.cos(theta), p[1] - self.l_p * np.sin(theta), theta])

    @property
    def output_speed_limit(self) -> float:
        """The per-axis limit on the output point's velocity w the MIQP may ask for, m/s (v_max)."""
        # The reference code's u_max on the output point's velocity. A diagonal or
        # sideways w can ask for more than v_max or omega_max; the safety filter,
        # applied last, projects every command onto the body's own limits.
        return self.v_max

    def input_from_output_velocity(self, x: np.ndarray, w: np.ndarray) -> np.ndarray:
        """The input [v, omega] that moves the output point at w (m/s) from state x: u = diag(1, 1/l_p) R(theta)^T w.

        The inverse of p' = R(theta) diag(1, l_p) u (the Robotarium's si_to_uni map).
        """
        c, s = np.cos(x[2]), np.sin(x[2])
        return np.array([c * w[0] + s * w[1], (-s * w[0] + c * w[1]) / self.l_p])

    @staticmethod
    def features(X: np.ndarray) -> np.ndarray:
        """GP inputs [x, y, cos(theta), sin(theta)] for states X (..., 3).

        The paper's disturbances depend on position and heading (an input push
        a cos(theta) [1, 0] is a cos(theta) [cos(theta), sin(theta), 0] in state
        space), and cos/sin make heading continuous across +-pi, which a raw
        theta input would not be.
        """
        X = np.asarray(X, dtype=float)
        out = np.empty(X.shape[:-1] + (4,))
        out[..., :2] = X[..., :2]
        out[..., 2] = np.cos(X[..., 2])
        out[..., 3] = np.sin(X[..., 2])
        return out

    @classmethod
    def state_from_pose(cls, x: float, y: float, theta: float = 0.0) -> np.ndarray:
        """The state of a robot whose body (not its look-ahead point) is at (x, y) with heading theta."""
        return np.array(cls.pose_state(x, y, theta))

    # --- plain floats (mrta.sim.kinds.base.RobotModel): the same maps as above, with math.cos/sin ---
    @classmethod
    def pose_state(cls, x: float, y: float, theta: float = 0.0) -> tuple[float, ...]:
        """(x, y, theta)."""
        return (float(x), float(y), float(theta))

    @property
    def input_limits(self) -> tuple[float, float]:
        """(v_max, omega_max)."""
        return (self.v_max, self.omega_max)

    def moved(self, x: Sequence[float], u: Sequence[float], dt: float) -> tuple[float, ...]:
        """x + g(x) u dt = x + [cos(theta) v, sin(theta) v, omega] dt (f = 0)."""
        return (x[0] + math.cos(x[2]) * u[0] * dt, x[1] + math.sin(x[2]) * u[0] * dt, x[2] + u[1] * dt)

    def point(self, x: Sequence[float]) -> tuple[float, float]:
        """[x + l_p cos(theta), y + l_p sin(theta)] at state x."""
        return (x[0] + self.l_p * math.cos(x[2]), x[1] + self.l_p * math.sin(x[2]))

    def point_map(self, x: Sequence[float]) -> tuple[tuple[float, float, float, float], tuple[float, float]]:
        """J = dp/dx g(x) = R(theta) diag(1, l_p) at state x; c = 0 (f = 0)."""
        c, s = math.cos(x[2]), math.sin(x[2])
        return (c, -self.l_p * s, s, self.l_p * c), (0.0, 0.0)

    def point_velocity(self, x: Sequence[float], xdot: Sequence[float]) -> tuple[float, float]:
        """dp/dx xdot at state x."""
        c, s = math.cos(x[2]), math.sin(x[2])
        return (xdot[0] - self.l_p * s * xdot[2], xdot[1] + self.l_p * c * xdot[2])

    def centre(self, x: Sequence[float]) -> tuple[float, float]:
        """(x, y): the wheels' axle midpoint, l_p behind the output point."""
        return (float(x[0]), float(x[1]))

    def centre_map(self, x: Sequence[float]) -> tuple[tuple[float, float, float, float], tuple[float, float]]:
        """K = [[cos(theta), 0], [sin(theta), 0]] at state x (only v moves the centre, along the heading); k = 0."""
        return (math.cos(x[2]), 0.0, math.sin(x[2]), 0.0), (0.0, 0.0)

    def centre_velocity(self, x: Sequence[float], xdot: Sequence[float]) -> tuple[float, float]:
        """(xdot[0], xdot[1])."""
        return (float(xdot[0]), float(xdot[1]))

    # --- every robot of this model at once (mrta.sim.team_maps): the float methods' numbers over arrays ---
    def batch_maps(self, X: np.ndarray) -> tuple[np.ndarray, ...]:
        """point, point_map, centre and centre_map of states X (m, 3), as arrays (m, 2), (m, 4), (m, 2) ..."""
        from mrta.sim.team_maps import cos_sin

        c, s = cos_sin(X[:, 2])
        zero = np.zeros((len(X), 2))
        p = np.stack((X[:, 0] + self.l_p * c, X[:, 1] + self.l_p * s), axis=1)
        J = np.stack((c, -self.l_p * s, s, self.l_p * c), axis=1)
        K = np.stack((c, zero[:, 0], s, zero[:, 0]), axis=1)
        return p, J, zero, X[:, :2].copy(), K, zero.copy()

    def batch_moved(self, X: np.ndarray, U: np.ndarray, dt: float) -> np.ndarray:
        """moved for states X (m, 3) and inputs U (m, 2) over dt (s)."""
        from mrta.sim.team_maps import cos_sin

        c, s = cos_sin(X[:, 2])
        return np.stack((X[:, 0] + c * U[:, 0] * dt, X[:, 1] + s * U[:, 0] * dt, X[:, 2] + U[:, 1] * dt), axis=1)

    def batch_input_from_output_velocity(self, X: np.ndarray, W: np.ndarray) -> np.ndarray:
        """input_from_output_velocity for states X (m, 3) and velocities W (m, 2), numpy's cos/sin as there."""
        c, s = np.cos(X[:, 2]), np.sin(X[:, 2])
        return np.stack((c * W[:, 0] + s * W[:, 1], (-s * W[:, 0] + c * W[:, 1]) / self.l_p), axis=1)
