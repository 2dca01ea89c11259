"""Task CBF rows: from robot states, the team's tasks, the step's time and an optional Psi to (Lg, r).

Task j is a CBF h_j(p, t) = -V_j(p, t) on the robot's output point p (the task
kinds, allocator/tasks/). The MIQP's input is the output point's velocity w
(sim/kinds/), so p' = J_p f(x) + w, and the CBF condition
dh/dt + gamma(h) >= 0 with dh/dt = grad_p h . p' + d_t h becomes the row
Lg_j . w + delta_j >= r_j with
    Lg_j = grad_p h_j,
    r_j  = -grad_p h_j . J_p f(x) - d_t h_j - gamma(h_j) [- min_k grad_x h_j(x)^T psi_k   (robust, eq. (12))],
d_t h_j the task's own time derivative at fixed p (zero for a static goal; a
moving goal's feed-forward), psi_k the learned disturbance's hull vertices in
state space. The minimum over the convex hull co{psi_k} is attained at a
vertex, so it is a min over the given points.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from mrta.allocator.tasks import Task, TaskSet, as_task_set
from mrta.allocator.tasks.base import Values
from mrta.sim.kinds import RobotModel
from mrta.sim.lazy import np  # numpy at first use: an agent reads scenarios without it

if TYPE_CHECKING:
    from numpy.typing import ArrayLike

    Tasks = TaskSet | Sequence[Task] | ArrayLike  # what as_task_set takes
    Pushes = Sequence[Any]  # per robot: output_disturbance (an array), or None (no model)

# 1/s. The default gain of the task rows: at 0.2 m/s a go-to-goal row
# 2 d |w| >= gain d^2 is feasible up to d = 0.4 / gain = 5 m from the goal, so
# the top task's row holds everywhere in the Robotarium arena (3.2 m x 2 m).
GAMMA_GAIN = 0.08


@dataclass(frozen=True)
class Gamma:
    """Extended class-K function of the task rows.

    Parameters
    ----------
    kind : str
        ``"linear"``: gamma(h) = gain * h; ``"cuberoot"``: gain * sign(h) |h|^(1/3)
        (the reference code's alternative).
    gain : float
        Positive gain, 1/s for ``"linear"`` (h in m^2). Default `GAMMA_GAIN` (0.08).
    """

    kind: str = "linear"
    gain: float = GAMMA_GAIN

    def __post_init__(self) -> None:
        if self.kind not in ("linear", "cuberoot"):
            raise ValueError(f"gamma.kind must be 'linear' or 'cuberoot', not {self.kind!r}")
        if not (math.isfinite(self.gain) and self.gain > 0):
            raise ValueError(f"gamma.gain must be a positive number, not {self.gain!r}")

    def __call__(self, h: ArrayLike) -> np.ndarray:
        h = np.asarray(h, dtype=float)
        out: np.ndarray = self.gain * h if self.kind == "linear" else self.gain * np.cbrt(h)
        return out


class TeamTerms:
    """What the rows and the specialization update need of the robots' states, computed once per step.

    From each kind's float maps (RobotModel.point, point_map; math.cos/sin, no small numpy arrays per
    robot): xs, the states as float lists; points (N, 2), the output points p(x); drift (N, 2) and
    input_maps (N, 2, 2): the output point moves at p' = input_maps u + drift (dp/dx f(x), dp/dx g(x)).
    A non-finite state (math.cos(inf) raises) gives NaN terms, as numpy's cos would.
    """

    __slots__ = ("xs", "points", "drift", "input_maps")

    def __init__(self, robots: Sequence[tuple[Any, ...]]):
        """robots: robot_terms(model, x) per robot."""
        n = len(robots)
        self.xs = [r[0] for r in robots]
        self.points = np.array([r[1] for r in robots], dtype=float).reshape(n, 2)
        self.input_maps = np.array([r[2] for r in robots], dtype=float).reshape(n, 2, 2)
        self.drift = np.array([r[3] for r in robots], dtype=float).reshape(n, 2)

    @classmethod
    def of(cls, models: Sequence[RobotModel], states: Sequence[ArrayLike]) -> TeamTerms:
        return team_terms(models, states)[1]


def team_terms(models: Sequence[RobotModel], states: Sequence[ArrayLike]) -> tuple[list[tuple[Any, ...]], TeamTerms]:
    """(robot_terms of every robot, their TeamTerms): all robots of a kind at once (mrta.sim.team_maps, the same
    numbers), robot by robot when a state is not finite."""
    from mrta.sim.team_maps import team_maps  # numpy's: not on an agent's import path

    maps = team_maps(models, states)
    if maps is None:
        robots = [robot_terms(m, x) for m, x in zip(models, states)]
        return robots, TeamTerms(robots)
    n = len(models)
    xs = [np.asarray(x, dtype=float).tolist() for x in states]
    p, J, c = (list(map(tuple, a.tolist())) for a in (maps.p, maps.J.reshape(n, 4), maps.c))
    terms = TeamTerms.__new__(TeamTerms)
    terms.xs, terms.points, terms.input_maps, terms.drift = xs, maps.p, maps.J, maps.c
    return list(zip(xs, p, J, c)), terms


_NAN_TERMS = ((math.nan, math.nan), (math.nan,) * 4, (math.nan, math.nan))


def robot_terms(model: RobotModel, x: ArrayLike) -> tuple[Any, ...]:
    """(x as a float list, p (2 floats), dp/dx g(x) row-major (4 floats), dp/dx f(x) (2 floats)): TeamTerms' row."""
    xl = np.asarray(x, dtype=float).tolist()
    try:
        p = model.point(xl)
        J, c = model.point_map(xl)
    except (ValueError, OverflowError):  # math.cos(+-inf)
        return (xl, *_NAN_TERMS)
    return xl, p, J, c


def output_disturbance(model: RobotModel, x: np.ndarray, psi: ArrayLike) -> np.ndarray:
    """The hull vertices psi (p, n_state) as pushes on the output point: dp/dx psi_k, shape (p, 2)."""
    pushes: np.ndarray = np.asarray(psi, dtype=float) @ model.output_jacobian(x).T
    return pushes


def _values(model: RobotModel, x: np.ndarray, tasks: TaskSet, t: float | None) -> tuple[np.ndarray, ...]:
    h, grad_p, dh_dt = tasks.values(TeamTerms.of([model], [x]).points[0], t)
    grad_x = grad_p @ model.output_jacobian(x)  # chain rule through p(x)
    return h, grad_p, grad_x, dh_dt


def task_values(model: RobotModel, x: np.ndarray, tasks: Tasks, t: float | None = None) -> tuple[np.ndarray, ...]:
    """h (M,), grad_p h (M, 2) and grad_x h (M, n) of every task at state x and time t.

    tasks: a TaskSet, a sequence of tasks, or go-to-goal goals (M, 2) (mrta.allocator.tasks.as_task_set).
    """
    return _values(model, x, as_task_set(tasks), t)[:3]


def energies(model: RobotModel, x: np.ndarray, tasks: Tasks, t: float | None = None) -> np.ndarray:
    """V_j = -h_j for every task (||p - goal_j||^2 for go-to-goal)."""
    return as_task_set(tasks).energies(TeamTerms.of([model], [x]).points[0], t)


def worst_disturbance_term(grad: np.ndarray, psi: np.ndarray | None) -> np.ndarray:
    """min_k grad h_j^T psi_k for every task j (0 without a disturbance model).

    grad (M, n) and psi (p, n) in one space: the state's (grad_x h, Psi) or the output point's
    (grad_p h, output_disturbance), the same number up to rounding (grad_x h = grad_p h dp/dx).
    """
    if psi is None or len(psi) == 0:
        return np.zeros(grad.shape[0])
    worst: np.ndarray = np.min(grad @ np.asarray(psi, dtype=float).T, axis=1)
    return worst


def worst_push_terms(grad_p: np.ndarray, pushes: Pushes) -> np.ndarray:
    """worst_disturbance_term in output-point space for the team: (N, M), row i the min over robot i's
    pushes (output_disturbance, or None: no model, 0) of grad_p h . push, in one product for the team.

    Robots with fewer vertices (another kind) repeat their first one: the minimum is the same.
    """
    n = grad_p.shape[0]
    have = [i for i, P in enumerate(pushes) if P is not None and len(P)]
    if not have:
        return np.zeros(grad_p.shape[:2])
    V = max(len(pushes[i]) for i in have)
    P = np.empty((len(have), V, 2))
    for j, i in enumerate(have):
        k = len(pushes[i])
        P[j, :k] = pushes[i]
        P[j, k:] = pushes[i][0]
    sel = rows_of(have, n)
    worst: np.ndarray = np.matmul(grad_p[sel], P.transpose(0, 2, 1)).min(axis=2)
    if len(have) == n:
        return worst
    out = np.zeros(grad_p.shape[:2])
    out[sel] = worst
    return out


def rows_of(idx: list[int], n: int) -> slice | list[int]:
    """An index for rows `idx` (ascending) of an n-row array: all of them as a slice (a view, no copy)."""
    return slice(None) if len(idx) == n else idx


def team_pushes(
    models: Sequence[RobotModel], states: Sequence[np.ndarray], psis: Sequence[Any] | None
) -> list[np.ndarray | None]:
    """output_disturbance per robot (None where psi is None or empty)."""
    if psis is None:
        return [None] * len(models)
    return [
        output_disturbance(m, x, psi) if psi is not None and len(psi) else None
        for m, x, psi in zip(models, states, psis)
    ]


def robot_rows(
    model: RobotModel, x: np.ndarray, tasks: Tasks, gamma: Gamma, psi: np.ndarray | None = None, t: float | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """(Lg (M, 2), r (M,)) for one robot in output-velocity space at time t; psi (p, n) gives the robust rows (eq. (12))."""
    Lg, r = team_rows([model], [x], tasks, gamma, [psi], t)
    return Lg[0], r[0]


def team_values(
    models: Sequence[RobotModel],
    states: Sequence[np.ndarray],
    tasks: Tasks,
    t: float | None = None,
    terms: TeamTerms | None = None,
) -> Values:
    """h (N, M), grad_p h (N, M, 2), dh/dt (N, M) of every task for every robot: one task evaluation for the team.

    Each robot's values are the ones task_values gives it alone (the same arithmetic, batched).
    terms: TeamTerms.of(models, states) when the caller has them already.
    """
    terms = terms if terms is not None else TeamTerms.of(models, states)
    return as_task_set(tasks).values(terms.points, t)


def team_rows(
    models: Sequence[RobotModel],
    states: Sequence[np.ndarray],
    tasks: Tasks,
    gamma: Gamma,
    psis: Sequence[Any] | None = None,
    t: float | None = None,
    values: Values | None = None,
    terms: TeamTerms | None = None,
    pushes: Pushes | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Stacked rows for the team at time t: Lg (N, M, 2), r (N, M), equal to robot_rows robot by robot.

    In output-point space: grad_x h . f(x) = grad_p h . (dp/dx f(x)), and the robust term is the
    worst of grad_p h over the vertices' pushes on the output point (output_disturbance).
    values: team_values(models, states, tasks, t), terms: TeamTerms.of(models, states), pushes:
    team_pushes(models, states, psis), when the caller has them already.
    """
    terms = terms if terms is not None else TeamTerms.of(models, states)
    h, grad_p, dh_dt = values if values is not None else team_values(models, states, tasks, t, terms)
    r = -(grad_p * terms.drift[:, None, :]).sum(-1) - dh_dt - gamma(h)
    pushes = pushes if pushes is not None else team_pushes(models, states, psis)
    if any(P is not None for P in pushes):
        r -= worst_push_terms(grad_p, pushes)
    return grad_p, r
