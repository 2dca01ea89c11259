"""The team in columns, for simulators that keep it that way (the Robotarium's `rps`).

rps hands out poses as one (3, N) array, rows [x; y; theta] (m, m, rad), and
takes inputs as one (2, N) array, rows [v; omega] (m/s, rad/s); its barrier
certificates are functions `certificate(dxu, poses) -> dxu` on those arrays.
The library's own functions take one state per robot (each of its kind's size:
3 for a unicycle, 2 for a single integrator) and inputs as rows (N, 2). These
helpers convert between the two, so an rps-style loop reads

    models = [Unicycle()] * N
    certificate = pose_filter(safety_filter(), models)        # rps signature
    inputs = allocator.step_poses(poses, models, safety=certificate)

A single integrator's column is [x; y; (ignored)] in, [vx; vy] (m/s) out.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import cast

import numpy as np
from numpy.typing import ArrayLike

from mrta.sim.kinds import RobotModel
from mrta.sim.safety import FilterFn

# certificate(inputs (2, N), poses (3, N)) -> inputs (2, N): the rps barrier-certificate signature.
PoseFilterFn = Callable[[np.ndarray, np.ndarray], np.ndarray]


def team_models(models: RobotModel | Sequence[RobotModel], n: int) -> list[RobotModel]:
    """One model per robot: `models` itself (checked to have n entries), or one model repeated n times.

    Parameters
    ----------
    models : RobotModel or sequence of RobotModel
        A model for every column, or one model for a homogeneous team.
    n : int
        Number of robots (columns).

    Returns
    -------
    list of RobotModel, length n.
    """
    if hasattr(models, "n_state"):
        return [cast(RobotModel, models)] * n  # one model (a sequence has no n_state)
    models = list(models)
    if len(models) != n:
        raise ValueError(f"{len(models)} robot models for {n} columns")
    return models


def states_from_poses(models: RobotModel | Sequence[RobotModel], poses: ArrayLike) -> list[np.ndarray]:
    """Per-robot states from a pose array.

    Parameters
    ----------
    models : RobotModel or sequence of RobotModel
        A model for every column, or one for all.
    poses : array_like, shape (3, N), or (2, N) if no robot is a unicycle
        Column i is robot i's [x; y; theta] (m, m, rad); a single integrator
        uses x and y only.

    Returns
    -------
    list of ndarray
        N states, each of shape (model.n_state,).
    """
    poses = np.asarray(poses, dtype=float)
    if poses.ndim != 2 or poses.shape[0] not in (2, 3):
        raise ValueError(f"poses must have shape (3, N) (rows x, y, theta), got {poses.shape}")
    models = team_models(models, poses.shape[1])
    if poses.shape[0] < max((m.n_state for m in models), default=0):
        raise ValueError(f"poses have {poses.shape[0]} rows; a unicycle needs 3 (x, y, theta)")
    return [m.state_from_pose(*poses[:, i]) for i, m in enumerate(models)]


def poses_from_states(states: Sequence[np.ndarray]) -> np.ndarray:
    """A (3, N) pose array from per-robot states; theta is 0 for robots without a heading.

    Parameters
    ----------
    states : sequence of ndarray
        N states of shape (2,) (single integrator) or (3,) (unicycle).

    Returns
    -------
    ndarray, shape (3, N): rows x (m), y (m), theta (rad).
    """
    poses = np.zeros((3, len(states)))
    for i, x in enumerate(states):
        x = np.asarray(x, dtype=float)
        poses[: len(x), i] = x
    return poses


def inputs_from_columns(inputs: ArrayLike, n: int) -> np.ndarray:
    """(N, 2) input rows from a (2, N) column array (shape checked).

    Parameters
    ----------
    inputs : array_like, shape (2, N)
        Column i is robot i's input ([v; omega] or [vx; vy]).
    n : int
        Number of robots expected.

    Returns
    -------
    ndarray, shape (N, 2).
    """
    inputs = np.asarray(inputs, dtype=float)
    if inputs.shape != (2, n):
        raise ValueError(f"inputs must have shape (2, {n}) (one column per robot), got {inputs.shape}")
    return inputs.T.copy()


def pose_filter(filter_fn: FilterFn, models: RobotModel | Sequence[RobotModel]) -> PoseFilterFn:
    """A safety filter with the signature of an rps barrier certificate.

    Parameters
    ----------
    filter_fn : FilterFn
        A filter from `sim.safety_filter(...)` (`mrta.sim.safety.create_safety_filter`),
        `filter_fn(models, states, u_rows) -> (u_safe_rows, info)`.
    models : RobotModel or sequence of RobotModel
        A model for every column, or one for all.

    Returns
    -------
    PoseFilterFn
        `certificate(inputs, poses) -> safe_inputs`: inputs and safe_inputs of
        shape (2, N), poses (3, N), as `uni_barrier_cert(dxu, x)` in rps. On a
        failed QP every robot gets zero (the filter's fallback); the info dict
        is dropped, call `filter_fn` itself to see it.
    """

    def certificate(inputs: ArrayLike, poses: ArrayLike) -> np.ndarray:
        states = states_from_poses(models, poses)
        team = team_models(models, len(states))
        u_safe, _ = filter_fn(team, states, inputs_from_columns(inputs, len(states)))
        return np.asarray(u_safe, dtype=float).T.copy()

    return certificate
