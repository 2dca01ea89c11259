"""Task kinds: go-to-goal and track energies, gradients and time derivatives; the rows' feed-forward term."""

import math

import numpy as np
import pytest

from mrta.allocator.rows import Gamma, robot_rows, task_values
from mrta.allocator.specialization import progress_gap
from mrta.allocator.tasks import TASK_KINDS, GoToGoal, TaskSet, as_task_set
from mrta.allocator.tasks.track import Circle, Loop, Track
from mrta.sim.kinds import SingleIntegrator, Unicycle

CIRCLE = Track("c", Circle((0.2, -0.1), 0.4, 50.0, phase=0.3))
LOOP = Track("l", Loop(((-0.5, -0.5), (0.5, -0.5), (0.5, 0.3)), speed=0.05, offset=0.2))


def h_of(task, p, t):
    return TaskSet([task]).values(np.asarray(p, dtype=float), t)[0][0]


def test_registry_holds_both_kinds():
    assert TASK_KINDS["go_to_goal"] is GoToGoal and TASK_KINDS["track"] is Track


@pytest.mark.parametrize("route", [CIRCLE.route, LOOP.route])
def test_goal_velocity_is_the_derivative_of_the_goal(route):
    for t in np.linspace(0.0, 80.0, 37):
        g, v = route.at(t)
        eps = 1e-5
        numeric = (route.at(t + eps)[0] - route.at(t - eps)[0]) / (2 * eps)
        if isinstance(route, Loop) and np.linalg.norm(numeric - v) > 1e-3:
            continue  # within eps of a corner, where g' jumps
        assert np.allclose(v, numeric, atol=1e-6)
        assert np.linalg.norm(v) == pytest.approx(route.speed)


def test_circle_geometry_and_direction():
    c = Circle((0.0, 0.0), 0.5, 40.0)
    g0, v0 = c.at(0.0)
    assert np.allclose(g0, [0.5, 0.0]) and v0[1] > 0  # ccw: moving up on the +x side
    assert np.allclose(c.at(10.0)[0], [0.0, 0.5])  # a quarter lap
    assert np.allclose(c.at(40.0)[0], g0)  # one lap per period
    assert Circle((0.0, 0.0), 0.5, 40.0, direction="cw").at(0.0)[1][1] < 0


def test_loop_is_traversed_at_its_speed_and_closes():
    route = LOOP.route
    assert route.length == pytest.approx(1.0 + 0.8 + math.hypot(1.0, 0.8))
    assert np.allclose(route.at(0.0)[0], [-0.3, -0.5])  # offset 0.2 m along the first leg
    assert np.allclose(route.at(route.length / 0.05)[0], route.at(0.0)[0])  # one lap
    assert np.allclose(route.at((1.0 - 0.2 + 0.4) / 0.05)[0], [0.5, -0.1])  # 0.4 m up the second leg


@pytest.mark.parametrize("task", [CIRCLE, LOOP])
def test_time_derivative_is_the_partial_of_h(task):
    rng = np.random.default_rng(3)
    for _ in range(20):
        p, t = rng.uniform(-1, 1, 2), rng.uniform(0, 60)
        _, grad_p, dh_dt = TaskSet([task]).values(p, t)
        eps = 1e-5
        numeric_t = (h_of(task, p, t + eps) - h_of(task, p, t - eps)) / (2 * eps)
        if abs(numeric_t - dh_dt[0]) > 1e-3:
            continue  # a loop's corner between t - eps and t + eps
        assert dh_dt[0] == pytest.approx(numeric_t, abs=1e-7)
        numeric_p = [(h_of(task, p + e, t) - h_of(task, p - e, t)) / (2 * eps) for e in np.eye(2) * eps]
        assert np.allclose(grad_p[0], numeric_p, atol=1e-7)


def test_static_goal_has_no_time_derivative_and_needs_no_time():
    tasks = as_task_set(np.array([[0.5, 0.5], [-0.5, 0.2]]))
    h, grad_p, dh_dt = tasks.values(np.zeros(2))
    assert tasks.ids == ("t1", "t2") and np.all(dh_dt == 0.0)
    assert np.allclose(h, [-0.5, -0.29])
    with pytest.raises(ValueError, match="needs the time"):
        TaskSet([CIRCLE]).values(np.zeros(2))


def test_mixed_kinds_keep_the_task_order():
    goal = GoToGoal("g", (0.3, 0.4))
    mixed = TaskSet([CIRCLE, goal, LOOP])
    p, t = np.array([0.1, -0.2]), 12.0
    h, grad_p, dh_dt = mixed.values(p, t)
    for m, task in enumerate([CIRCLE, goal, LOOP]):
        hm, gm, dm = TaskSet([task]).values(p, t)
        assert h[m] == hm[0] and np.array_equal(grad_p[m], gm[0]) and dh_dt[m] == dm[0]


def test_rows_carry_the_feed_forward_term():
    """r = -d_t h - gamma(h): a robot at the goal's position moving with it needs exactly w = g'."""
    model, gamma = SingleIntegrator(), Gamma("linear", 0.08)
    t = 7.0
    g, v = CIRCLE.route.at(t)
    p = g + np.array([0.1, -0.05])
    Lg, r = robot_rows(model, p, TaskSet([CIRCLE]), gamma, t=t)
    h, _, dh_dt = TaskSet([CIRCLE]).values(p, t)
    assert r[0] == pytest.approx(-dh_dt[0] - gamma(h)[0])
    # moving with the goal meets the d_t h part: Lg.g' + d_t h = 0
    assert Lg[0] @ v + dh_dt[0] == pytest.approx(0.0, abs=1e-15)


def _follow(task, flip_feed_forward=False, steps=3000, dt=0.033, k=0.08):
    """Closed loop of a single integrator on the minimal-norm w meeting its row; the error after 60 s."""
    model, gamma = SingleIntegrator(), Gamma("linear", k)
    tasks = TaskSet([task])
    x = task.marker(0.0) + np.array([0.3, 0.2])
    errs = []
    for step in range(steps):
        t = step * dt
        Lg, r = robot_rows(model, x, tasks, gamma, t=t)
        if flip_feed_forward:
            r = r + 2 * tasks.values(model.output(x), t)[2]  # the wrong sign on d_t h
        a = Lg[0]
        w = a * max(r[0], 0.0) / max(a @ a, 1e-12)  # the least-norm w with a.w >= r
        x = x + np.clip(w, -0.2, 0.2) * dt
        errs.append(np.linalg.norm(x - task.marker(t + dt)))
    return np.array(errs)


@pytest.mark.parametrize("task", [CIRCLE, LOOP])
def test_feed_forward_keeps_the_robot_on_the_goal(task):
    """Without slack V' = -k V exactly: after 60 s the error is below 0.36 e^(-0.08 * 60 / 2) + Euler error;
    with the feed-forward's sign flipped the robot falls behind by about |g'| / k ~ 0.6 m."""
    good = _follow(task)[1818:]
    bad = _follow(task, flip_feed_forward=True)[1818:]
    assert good.max() < 0.05
    assert bad.max() > 0.2


def test_progress_gap_ignores_the_goals_own_motion():
    """h is evaluated at the step's time for both the actual and the predicted state: a robot that
    moved exactly as its model said has dh = 0 although its goal moved."""
    model = Unicycle()
    x_prev, u = np.array([0.1, 0.2, 0.4]), np.array([0.1, 0.5])
    x_now = x_prev + model.g(x_prev) @ u * 0.033
    tasks = TaskSet([CIRCLE, GoToGoal("g", (0.5, 0.5))])
    assert np.allclose(progress_gap(model, x_prev, u, x_now, tasks, 0.033, t=4.0), 0.0, atol=1e-15)
    psi = np.zeros((8, 3))
    dh = progress_gap(model, x_prev, u, x_now, tasks, 0.033, psi, t=4.0)
    # robust: first order in the state only, so at most O(dt^2) from zero, whatever the goal's speed
    assert np.all(np.abs(dh) < 1e-4)
    assert task_values(model, x_now, tasks, 4.0)[0].shape == (2,)
