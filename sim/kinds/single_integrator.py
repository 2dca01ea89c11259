"""The paper's "simulated quadcopter": a planar single integrator p' = u, |u| <= u_max element-wise."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import ClassVar

from mrta.sim.kinds.base import KindStyle
from mrta.sim.lazy import np
from mrta.sim.robotarium import OUTPUT_SPEED_MAX, ROBOT_RADIUS

OUTPUT_SPEED_TOP = 0.3  # m/s per axis: the most a body may announce (a robot of this arena's scale)


@dataclass(frozen=True)
class SingleIntegrator:
    """Planar p' = u, state [x, y] = its output point; no heading, no disturbance from the ground."""

    speed_max: float = OUTPUT_SPEED_MAX  # m/s, per-axis |u| limit

    kind: ClassVar[str] = "single_integrator"
    n_state: ClassVar[int] = 2
    heading_index: ClassVar[int | None] = None
    on_ground: ClassVar[bool] = False
    n_features: ClassVar[int] = 2
    input_names: ClassVar[tuple[str, ...]] = ("vx", "vy")
    twist_fields: ClassVar[tuple[str, ...]] = ("linear.x", "linear.y")  # [vx, vy]
    style: ClassVar[KindStyle] = KindStyle("quadcopter", (0, (4, 2)), ROBOT_RADIUS, heading_arrow=False)
    # what a body may announce (mrta.sim.kinds.make_model): from a twentieth of the default to the physical top
    param_range: ClassVar[dict[str, tuple[float, float]]] = {"speed_max": (OUTPUT_SPEED_MAX / 20, OUTPUT_SPEED_TOP)}
    body_radius: ClassVar[float] = ROBOT_RADIUS  # m, a GRITSbot's (the paper simulates the quadcopters as such)

    @property
    def u_max(self) -> np.ndarray:
        """|u| limits [speed_max, speed_max], m/s, shape (2,)."""
        return np.array([self.speed_max, self.speed_max])

    def f(self, x: np.ndarray) -> np.ndarray:
        """Drift f(x), shape (2,): zero."""
        return np.zeros(2)

    def g(self, x: np.ndarray) -> np.ndarray:
        """Input matrix g(x) = I, shape (2, 2), at any state x."""
        return np.eye(2)

    def output(self, x: np.ndarray) -> np.ndarray:
        """The output point p(x) = x (m), shape (2,)."""
        return np.array(x[:2], dtype=float)

    def output_jacobian(self, x: np.ndarray) -> np.ndarray:
        """d p / d x = I, shape (2, 2), at any state x."""
        return np.eye(2)

    def state_from_output(self, p: np.ndarray, theta: float = 0.0) -> np.ndarray:
        """The state (2,) whose output point is p (m); theta is ignored (no heading)."""
        return np.array(p[:2], dtype=float)

    @property
    def output_speed_limit(self) -> float:
        """The per-axis limit on the output point's velocity the MIQP may ask for, m/s (speed_max)."""
        return self.speed_max

    def input_from_output_velocity(self, x: np.ndarray, w: np.ndarray) -> np.ndarray:
        """The input that moves the output point at w (m/s) from state x: u = w."""
        return np.array(w[:2], dtype=float)

    @staticmethod
    def features(X: np.ndarray) -> np.ndarray:
        """GP inputs [x, y] for states X (..., 2)."""
        return np.array(np.asarray(X, dtype=float)[..., :2])

    @classmethod
    def state_from_pose(cls, x: float, y: float, theta: float = 0.0) -> np.ndarray:
        """The state at (x, y); theta is ignored (no heading)."""
        return np.array(cls.pose_state(x, y, theta))

    # --- plain floats (mrta.sim.kinds.base.RobotModel) ---
    @classmethod
    def pose_state(cls, x: float, y: float, theta: float = 0.0) -> tuple[float, ...]:
        """(x, y); theta is ignored."""
        return (float(x), float(y))

    @property
    def input_limits(self) -> tuple[float, float]:
        """(speed_max, speed_max), m/s."""
        return (self.speed_max, self.speed_max)

    def moved(self, x: Sequence[float], u: Sequence[float], dt: float) -> tuple[float, ...]:
        """x + u dt."""
        return (x[0] + u[0] * dt, x[1] + u[1] * dt)

    def point(self, x: Sequence[float]) -> tuple[float, float]:
        """p = x."""
        return (float(x[0]), float(x[1]))

    def point_map(self, x: Sequence[float]) -> tuple[tuple[float, float, float, float], tuple[float, float]]:
        """J = I and c = 0 at any state x."""
        return (1.0, 0.0, 0.0, 1.0), (0.0, 0.0)

    def point_velocity(self, x: Sequence[float], xdot: Sequence[float]) -> tuple[float, float]:
        """p' = xdot at any state x."""
        return (float(xdot[0]), float(xdot[1]))

    def centre(self, x: Sequence[float]) -> tuple[float, float]:
        """The output point itself: (x[0], x[1]) of state x."""
        return (float(x[0]), float(x[1]))

    def centre_map(self, x: Sequence[float]) -> tuple[tuple[float, float, float, float], tuple[float, float]]:
        """The output point's at any state x: K = I, k = 0."""
        return (1.0, 0.0, 0.0, 1.0), (0.0, 0.0)

    def centre_velocity(self, x: Sequence[float], xdot: Sequence[float]) -> tuple[float, float]:
        """p' = xdot."""
        return (float(xdot[0]), float(xdot[1]))

    # --- every robot of this model at once (mrta.sim.team_maps): the float methods' numbers over arrays ---
    def batch_maps(self, X: np.ndarray) -> tuple[np.ndarray, ...]:
        """point, point_map, centre and centre_map of states X (m, 2), as arrays (m, 2), (m, 4), (m, 2) ..."""
        eye = np.tile([1.0, 0.0, 0.0, 1.0], (len(X), 1))
        return X[:, :2].copy(), eye, np.zeros((len(X), 2)), X[:, :2].copy(), eye.copy(), np.zeros((len(X), 2))

    def batch_moved(self, X: np.ndarray, U: np.ndarray, dt: float) -> np.ndarray:
        """moved for states X (m, 2) and inputs U (m, 2) over dt (s)."""
        return np.stack((X[:, 0] + U[:, 0] * dt, X[:, 1] + U[:, 1] * dt), axis=1)

    def batch_input_from_output_velocity(self, X: np.ndarray, W: np.ndarray) -> np.ndarray:
        """input_from_output_velocity for states X (m, 2) and velocities W (m, 2): W."""
        return np.array(W[:, :2], dtype=float)
