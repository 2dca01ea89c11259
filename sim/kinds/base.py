"""What every robot kind provides (the `RobotModel` protocol), how it is drawn (`KindStyle`), and the
helpers that read a kind's declarations (heading, angle wrapping, the nominal Euler step).

A robot kind is one module in sim/kinds/ with one frozen dataclass implementing
`RobotModel`, registered in `mrta.sim.kinds.ROBOT_KINDS`. Everything else (the world,
the learner's features and labels, the wire's state sizes, scenario parsing,
plots and the Rerun view) reads the kind's declarations instead of testing its name.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, ClassVar, Protocol, TypeVar, runtime_checkable

from mrta.sim.lazy import np

if TYPE_CHECKING:
    import numpy

_Vec = TypeVar("_Vec", list[Any], "numpy.ndarray")  # a state as a list or an array (wrap_heading)


@dataclass(frozen=True)
class KindStyle:
    """How a kind is drawn: the plots' legend label and path line style, the viewer's marker."""

    label: str  # legend text ("ground robot")
    linestyle: object  # matplotlib line style of its path ("-" or a dash tuple)
    radius: float  # m, the marker drawn at its output point (plots and Rerun)
    heading_arrow: bool  # draw its heading (the state entry `heading_index`) as an arrow


@runtime_checkable
class RobotModel(Protocol):
    """Nominal control-affine model x' = f(x) + g(x) u (u in R^2) with a 2-D output point p(x).

    The allocator commands every robot through its output point's velocity w
    (|w_k| <= output_speed_limit per axis); `input_from_output_velocity` maps w to
    the native input, whose box limit is `u_max`. Class-level declarations:
    kind (registry name), n_state, heading_index (the state entry that is an angle,
    wrapped to (-pi, pi], or None), on_ground (ground disturbances act on it by
    default), n_features (size of `features`), input_names (of u[0], u[1], for
    the viewer), twist_fields (the ROS Twist fields they are sent in), style, param_range (per
    parameter, the closed range (lo, hi) of values a body may announce: mrta.sim.kinds.make_model).
    """

    kind: ClassVar[str]
    n_state: ClassVar[int]
    heading_index: ClassVar[int | None]
    on_ground: ClassVar[bool]
    n_features: ClassVar[int]
    input_names: ClassVar[tuple[str, ...]]
    twist_fields: ClassVar[tuple[str, ...]]
    style: ClassVar[KindStyle]
    param_range: ClassVar[dict[str, tuple[float, float]]]
    body_radius: ClassVar[float]

    @property
    def u_max(self) -> np.ndarray:
        """|u| limits of the native input, shape (2,), native units."""
        ...

    @property
    def output_speed_limit(self) -> float:
        """The per-axis limit on the output-point velocity w the MIQP may ask for, m/s."""
        ...

    def f(self, x: np.ndarray) -> np.ndarray:
        """Drift f(x), shape (n_state,), at state x."""
        ...

    def g(self, x: np.ndarray) -> np.ndarray:
        """Input matrix g(x), shape (n_state, 2), at state x."""
        ...

    def output(self, x: np.ndarray) -> np.ndarray:
        """The output point p(x), m, shape (2,): where the task CBFs act."""
        ...

    def output_jacobian(self, x: np.ndarray) -> np.ndarray:
        """d p / d x at state x, shape (2, n_state)."""
        ...

    def input_from_output_velocity(self, x: np.ndarray, w: np.ndarray) -> np.ndarray:
        """The native input (2,) that moves the output point at velocity w (m/s) from state x."""
        ...

    def state_from_output(self, p: np.ndarray, theta: float = 0.0) -> np.ndarray:
        """The state whose output point is p (m), at heading theta (rad) if the kind has one."""
        ...

    @staticmethod
    def features(X: np.ndarray) -> np.ndarray:
        """The GP's inputs for states X (..., n_state), shape (..., n_features)."""
        ...

    @classmethod
    def state_from_pose(cls, x: float, y: float, theta: float = 0.0) -> np.ndarray:
        """The state of a robot whose body is at (x, y) with heading theta (a scenario's start, a ROS pose)."""
        ...

    # Plain floats, no numpy (an agent's simulated body and its own safety filter, mrta.sim.dynamics and
    # mrta.sim.robot_filter): x is any sequence of n_state floats, the results are tuples.

    @classmethod
    def pose_state(cls, x: float, y: float, theta: float = 0.0) -> tuple[float, ...]:
        """state_from_pose(x, y, theta) as a tuple of floats."""
        ...

    @property
    def input_limits(self) -> tuple[float, float]:
        """u_max as a tuple (2 floats)."""
        ...

    def moved(self, x: Sequence[float], u: Sequence[float], dt: float) -> tuple[float, ...]:
        """One explicit Euler step x + (f(x) + g(x) u) dt (dt in s), heading not wrapped (mrta.sim.dynamics.true_step
        wraps it)."""
        ...

    def point(self, x: Sequence[float]) -> tuple[float, float]:
        """The output point p(x) at state x, (px, py)."""
        ...

    def point_map(self, x: Sequence[float]) -> tuple[tuple[float, float, float, float], tuple[float, float]]:
        """((J00, J01, J10, J11), (c0, c1)) at state x: p' = J u + c, J = dp/dx g(x) row by row, c = dp/dx f(x)."""
        ...

    def point_velocity(self, x: Sequence[float], xdot: Sequence[float]) -> tuple[float, float]:
        """dp/dx xdot at state x: the output point's velocity when the state moves at xdot."""
        ...

    def centre(self, x: Sequence[float]) -> tuple[float, float]:
        """The centre of the robot's body at state x, (cx, cy)."""
        ...

    def centre_map(self, x: Sequence[float]) -> tuple[tuple[float, float, float, float], tuple[float, float]]:
        """((K00, K01, K10, K11), (k0, k1)) at state x: the centre moves at c' = K u + k (dc/dx g and dc/dx f)."""
        ...

    def centre_velocity(self, x: Sequence[float], xdot: Sequence[float]) -> tuple[float, float]:
        """dc/dx xdot at state x: the body centre's velocity when the state moves at xdot."""
        ...


def wrap_angle(a: float) -> float:
    """Wrap to (-pi, pi]."""
    # Python's float % is numpy's np.mod for floats, operation for operation (fmod, then the divisor's sign).
    return float(math.pi - (math.pi - a) % (2.0 * math.pi))


def heading(model: RobotModel, x: Sequence[float] | np.ndarray) -> float:
    """The robot's heading (its `heading_index` entry); 0 for kinds without one."""
    return float(x[model.heading_index]) if model.heading_index is not None else 0.0


def wrap_heading(model: RobotModel | type[RobotModel], v: _Vec) -> _Vec:
    """Wrap the heading entry of a state, or of a state difference (a turn across +-pi), in place; returns v
    (an array or a list)."""
    if model.heading_index is not None:
        v[model.heading_index] = wrap_angle(v[model.heading_index])
    return v


def nominal_step(model: RobotModel, x: np.ndarray, u: np.ndarray, dt: float) -> np.ndarray:
    """One explicit Euler step of the nominal model (the paper's eq. for x_sim)."""
    out: np.ndarray = x + (model.f(x) + model.g(x) @ u) * dt
    return out
