"""Row builders: go-to-goal CBF rows for both robot types, gamma, and the robust term."""

import numpy as np
import pytest

from mrta.allocator.rows import Gamma, robot_rows, task_values, worst_disturbance_term
from mrta.sim.robots import SingleIntegrator, Unicycle

GOALS = np.array([[1.0, 0.5], [-0.5, -0.2]])


def numeric_grad(fun, x, eps=1e-6):
    return np.array([(fun(x + eps * e) - fun(x - eps * e)) / (2 * eps) for e in np.eye(len(x))]).T


@pytest.mark.parametrize(
    "model,x", [(Unicycle(), np.array([0.2, -0.3, 0.7])), (SingleIntegrator(), np.array([0.2, -0.3]))]
)
def test_task_gradient_matches_finite_differences(model, x):
    h, grad_p, grad_x = task_values(model, x, GOALS)
    assert np.allclose(grad_x, numeric_grad(lambda z: task_values(model, z, GOALS)[0], x), atol=1e-6)
    assert np.allclose(h, -np.sum((model.output(x) - GOALS) ** 2, axis=1))


def test_unicycle_rows_predict_the_output_point_motion():
    """Lg . w is dh/dt when the body applies the input that makes its output point move at w."""
    model, x, w, dt = Unicycle(), np.array([0.2, -0.3, 0.7]), np.array([0.05, -0.08]), 1e-6
    Lg, _ = robot_rows(model, x, GOALS, Gamma())
    u = model.input_from_output_velocity(x, w)
    x_next = x + model.g(x) @ u * dt
    dh = (task_values(model, x_next, GOALS)[0] - task_values(model, x, GOALS)[0]) / dt
    assert np.allclose(Lg @ w, dh, atol=1e-5)


def test_output_velocity_maps_back_to_the_commanded_output_motion():
    """input_from_output_velocity inverts p' = R(theta) diag(1, l_p) u for every heading."""
    model = Unicycle()
    for theta in np.linspace(-np.pi, np.pi, 37):
        x = np.array([0.1, -0.2, theta])
        w = np.array([0.13, -0.07])
        J = model.output_jacobian(x) @ model.g(x)
        assert np.allclose(J @ model.input_from_output_velocity(x, w), w)


@pytest.mark.parametrize("kind,expect", [("linear", lambda h: 0.7 * h), ("cuberoot", lambda h: 0.7 * np.cbrt(h))])
def test_gamma(kind, expect):
    h = np.array([-2.0, -0.001, 0.0, 0.5])
    assert np.allclose(Gamma(kind, 0.7)(h), expect(h))


def test_gamma_rejects_bad_config():
    with pytest.raises(ValueError):
        Gamma("quadratic", 1.0)
    with pytest.raises(ValueError):
        Gamma("linear", -1.0)


def test_baseline_row_is_minus_gamma_for_driftless_robots():
    model, x = SingleIntegrator(), np.array([0.0, 0.0])
    Lg, r = robot_rows(model, x, GOALS, Gamma("linear", 2.0))
    assert np.allclose(r, 2.0 * np.sum(GOALS**2, axis=1))
    assert np.allclose(Lg, 2.0 * GOALS)  # grad_p h = -2 (p - goal)


def test_robust_term_is_min_over_hull_vertices():
    model, x = Unicycle(), np.array([0.0, 0.0, 0.0])
    psi = np.array([[0.05, 0.0, 0.0], [-0.05, 0.0, 0.0], [0.0, 0.05, 0.0], [0.0, -0.05, 0.0]])
    _, r0 = robot_rows(model, x, GOALS, Gamma())
    _, r1 = robot_rows(model, x, GOALS, Gamma(), psi)
    _, _, grad_x = task_values(model, x, GOALS)
    worst = np.min(grad_x @ psi.T, axis=1)
    assert np.allclose(r1, r0 - worst)
    assert np.all(r1 >= r0)  # a disturbance can only make a task harder
    # the min over the hull equals the min over its vertices: check against dense convex combinations
    w = np.random.default_rng(0).dirichlet(np.ones(4), size=2000)
    assert np.all((grad_x @ (w @ psi).T).min(axis=1) >= worst - 1e-12)
    assert np.allclose(worst_disturbance_term(grad_x, None), 0.0)


def test_specialization_update_ignores_non_finite_progress():
    from mrta.allocator.specialization import progress_gap, update_specialization

    model = Unicycle()
    with np.errstate(over="ignore", invalid="ignore"):  # the absurd state overflows, as it would live
        dh = progress_gap(model, np.array([1e300, 0.0, 0.0]), np.zeros(2), np.array([0.0, 0.0, 0.0]), GOALS, 0.033)
    s = update_specialization(np.array([0.7, 0.4]), np.array([1.0, 0.0]), dh, 1.0)
    assert np.array_equal(s, [0.7, 0.4])
    s = update_specialization(np.array([0.7, 0.4]), np.array([1.0, 0.0]), np.array([-0.1, 0.0]), 2.0)
    assert np.allclose(s, [0.5, 0.4])


@pytest.mark.parametrize("robust", [False, True])
def test_team_rows_equal_each_robots_own_rows_bit_for_bit(robust):
    """The batched team rows (one task evaluation for the team) are robot_rows robot by robot, exactly,
    for mixed robot kinds and mixed task kinds (fixed goals and moving ones)."""
    from mrta.allocator.rows import team_rows, team_values
    from mrta.allocator.tasks import TaskSet
    from mrta.allocator.tasks.go_to_goal import go_to_goal_tasks
    from mrta.allocator.tasks.track import Circle, Track

    rng = np.random.default_rng(3)
    tasks = TaskSet(
        [
            *go_to_goal_tasks([[-0.5, 0.5], [0.9, -0.2]]),
            Track("c", Circle((0.2, -0.1), 0.4, 50.0)),
            *go_to_goal_tasks([[1.1, 0.7]], ids=["t9"]),
        ]
    )
    models = [Unicycle() if rng.random() < 0.5 else SingleIntegrator() for _ in range(9)]
    states = [rng.uniform(-1, 1, m.n_state) for m in models]
    psis = [rng.normal(0, 0.05, (4, m.n_state)) for m in models] if robust else None
    gamma, t = Gamma("cuberoot", 0.7), 12.3
    Lg, r = team_rows(models, states, tasks, gamma, psis, t)
    h = team_values(models, states, tasks, t)[0]
    for i, (m, x) in enumerate(zip(models, states)):
        Lg_i, r_i = robot_rows(m, x, tasks, gamma, psis[i] if robust else None, t)
        np.testing.assert_array_equal(Lg[i], Lg_i)
        np.testing.assert_array_equal(r[i], r_i)
        np.testing.assert_array_equal(h[i], task_values(m, x, tasks, t)[0])
