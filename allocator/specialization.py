"""The adaptive specialization law (paper eqs. (5)-(6) and (13)-(15)), pure functions.

    s_ij[k+1] = clip(s_ij[k] + beta_1 * alpha*_ij[k] * dh_ij[k], 0, 1)

dh compares the progress the robot made on each task with the progress its model predicted for the
input it was given: the nominal model (baseline), or the worst trajectory of the learned differential
inclusion (robust), everything predicted at x_act[k-1], u[k-1], Psi(x_act[k-1]). So a disturbance the
model already accounts for does not lower s; one beyond it (the hull is capped at d_max) still does.
Time-varying tasks: every h is evaluated at the time of x_act[k], also those at x_act[k-1], which removes
the goal's own motion over the step exactly (a first-order expansion in time would leave a drift of s
on a circle). The formulas and that argument: docs/method.md sec. 6.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

from mrta.allocator.rows import TeamTerms, rows_of, task_values, team_pushes, worst_push_terms
from mrta.allocator.tasks import as_task_set
from mrta.sim.kinds import RobotModel
from mrta.sim.lazy import np  # numpy at first use: an agent reads scenarios without it

if TYPE_CHECKING:
    from numpy.typing import ArrayLike

    from mrta.allocator.rows import Pushes, Tasks

BETA = 1.0  # default update rate beta_1, 1 / (unit of h = m^2): s falls by 0.1 per 0.1 m^2 of missed progress


def progress_gap(
    model: RobotModel,
    x_prev: np.ndarray,
    u_prev: np.ndarray,
    x_now: np.ndarray,
    tasks: Tasks,
    dt: float,
    psi_prev: np.ndarray | None = None,
    t: float | None = None,
    h_now: np.ndarray | None = None,
) -> np.ndarray:
    """dh_j for every task j: baseline without psi_prev, robust (eq. (14)-(15)) with it.

    t: the time of x_now (s), at which every h is evaluated (see the module docstring);
    needed only when a task moves. tasks: as for allocator.rows.task_values.
    h_now: h of every task at x_now and t, when the caller has it (the step's rows need it too).
    """
    tasks = as_task_set(tasks)
    if h_now is None:
        h_now = task_values(model, x_now, tasks, t)[0]
    dh: np.ndarray = progress_gaps([model], [x_prev], [u_prev], np.asarray(h_now)[None], tasks, dt, [psi_prev], t)[0]
    return dh


def progress_gaps(
    models: Sequence[RobotModel],
    xs_prev: Sequence[ArrayLike],
    us_prev: Sequence[Sequence[float] | np.ndarray],
    h_now: np.ndarray,
    tasks: Tasks,
    dt: float,
    psis_prev: Sequence[Any] | None = None,
    t: float | None = None,
    terms_prev: TeamTerms | None = None,
    pushes_prev: Pushes | None = None,
) -> np.ndarray:
    """progress_gap for N robots at once: dh (N, M); h_now (N, M) at their states now and t.

    psis_prev: one Psi or None per robot (robust where given), or None (baseline for all).
    terms_prev: allocator.rows.TeamTerms.of(models, xs_prev), pushes_prev: mrta.allocator.rows.team_pushes of
    xs_prev and psis_prev, when the caller kept them from the last step.
    One task evaluation for the baseline robots' predicted states and one for the robust robots'
    previous states (the same values robot by robot: mrta.allocator.tasks.TaskSet.values). The robust
    prediction is in output-point space: grad_x h . xdot = grad_p h . p', p' = dp/dx g u + dp/dx f.
    """
    tasks = as_task_set(tasks)
    psis_prev = [None] * len(models) if psis_prev is None else psis_prev
    terms = terms_prev if terms_prev is not None else TeamTerms.of(models, xs_prev)
    dh = np.empty(np.shape(h_now))
    plain = [i for i, psi in enumerate(psis_prev) if psi is None]
    robust = [i for i, psi in enumerate(psis_prev) if psi is not None]
    if plain:  # the nominal Euler step (RobotModel.moved), in floats
        from mrta.sim.team_maps import moved_points  # numpy's: not on an agent's import path

        points = moved_points([models[i] for i in plain], [terms.xs[i] for i in plain], [us_prev[i] for i in plain], dt)
        sel = rows_of(plain, len(models))
        dh[sel] = h_now[sel] - tasks.values(points, t)[0]
    if robust:
        sel = rows_of(robust, len(models))
        h, grad_p, _ = tasks.values(terms.points[sel], t)
        u = np.array([us_prev[i] for i in robust], dtype=float).reshape(len(robust), 2)
        p_dot = (terms.input_maps[sel] * u[:, None, :]).sum(-1) + terms.drift[sel]
        pushes = (
            [pushes_prev[i] for i in robust]
            if pushes_prev is not None
            else team_pushes([models[i] for i in robust], [terms.xs[i] for i in robust], [psis_prev[i] for i in robust])
        )
        pred = h + dt * (grad_p * p_dot[:, None, :]).sum(-1) + dt * worst_push_terms(grad_p, pushes)
        dh[sel] = h_now[sel] - pred
    return dh


def judged_input(
    seq_prev: int, seq_now: int, committed: Sequence[float] | None, applied: Sequence[float] | None
) -> tuple[float, float] | None:
    """The input to judge a robot's last interval with in real time, or None to leave the interval out.

    An interval is judged when its two states are consecutive (the robot's own counter advanced by one: one
    period, no state skipped or reused), with the input the robot says it applied over it (its state's `u`:
    the allocator's command it held, as its own guard passed it); it is left out when the robot was stopped
    instead (it says u = 0 while a nonzero input was committed: its watchdog stopped it). A robot that did not
    execute the allocator's commands made no progress for reasons that say nothing of its capability
    (docs/method.md sec. 6, "Real time").
    """
    if seq_now != seq_prev + 1 or applied is None or len(applied) != 2:
        return None
    u = (float(applied[0]), float(applied[1]))
    moving = committed is not None and any(float(c) != 0.0 for c in committed)
    if u == (0.0, 0.0) and moving:
        return None
    return u


def update_specialization(s: np.ndarray, alpha: np.ndarray, dh: np.ndarray, beta: float) -> np.ndarray:
    """One step of eq. (5)/(13): only the task the robot was assigned changes.

    A non-finite dh (an absurd state, e.g. x = 1e300, gives inf - inf) teaches
    nothing: that step leaves s as it was instead of poisoning it with NaN forever.
    """
    dh = np.where(np.isfinite(dh), dh, 0.0)
    s_new: np.ndarray = np.minimum(np.maximum(s + beta * alpha * dh, 0.0), 1.0)  # np.clip's values, not its cost
    return s_new
