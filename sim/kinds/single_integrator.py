"""The paper's "simulated quadcopter": a planar single integrator p' = u, |u| <= u_max element-wise."""
from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from sim.kinds.base import KindStyle
from sim.robotarium import OUTPUT_SPEED_MAX, ROBOT_RADIUS


@dataclass(frozen=True)
class SingleIntegrator:
    """Planar p' = u, state [x, y] = its output point; no heading, no disturbance from the ground."""

    speed_max: float = OUTPUT_SPEED_MAX

    kind: ClassVar[str] = "single_integrator"
    n_state: ClassVar[int] = 2
    heading_index: ClassVar[int | None] = None
    on_ground: ClassVar[bool] = False
    n_features: ClassVar[int] = 2
    input_names: ClassVar[tuple] = ("vx", "vy")
    twist_fields: ClassVar[tuple] = ("linear.x", "linear.y")  # [vx, vy]
    style: ClassVar[KindStyle] = KindStyle("quadcopter", (0, (4, 2)), ROBOT_RADIUS, heading_arrow=False)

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

    @staticmethod
    def features(X: np.ndarray) -> np.ndarray:
        """GP inputs [x, y] for states X (..., 2)."""
        return np.array(np.asarray(X, dtype=float)[..., :2])

    @classmethod
    def state_from_pose(cls, x: float, y: float, theta: float = 0.0) -> np.ndarray:
        """The state at (x, y); theta is ignored (no heading)."""
        return np.array([x, y])
