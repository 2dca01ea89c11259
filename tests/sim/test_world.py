import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from mrta.sim.robots import SingleIntegrator, Unicycle
from mrta.sim.world import (
    DT,
    Arena,
    DisturbanceRegion,
    SafetyMonitor,
    World,
    count_violations,
    disturbed_input,
    wrap_angle,
)

UNI, SI = Unicycle(), SingleIntegrator()
REGION = DisturbanceRegion(0.0, 1.0, -0.5, 0.5, a=0.02)  # affects unicycles only (default)


def test_arena_contains_and_margin():
    arena = Arena()
    assert arena.contains([1.6, -1.0]) and arena.contains([0.0, 0.0])
    assert not arena.contains([1.61, 0.0]) and not arena.contains([0.0, -1.01])
    assert not arena.contains([1.55, 0.0], margin=0.1)
    assert not arena.contains([np.nan, 0.0])


def test_single_integrator_euler_step_is_analytic():
    w = World(["q"], [SI], [np.array([0.1, -0.2])])
    res = w.step(np.array([[0.1, -0.05]]), 0.05)
    np.testing.assert_allclose(w.states[0], [0.1 + 0.005, -0.2 - 0.0025])
    np.testing.assert_allclose(res.xdot[0], [0.1, -0.05])
    assert w.k == 1 and w.t == pytest.approx(0.05)


def test_unicycle_euler_step_is_analytic():
    x0 = np.array([0.3, 0.4, 0.7])
    w = World(["r"], [UNI], [x0])
    res = w.step(np.array([[0.15, -1.2]]), DT)
    expect = [0.3 + 0.15 * np.cos(0.7) * DT, 0.4 + 0.15 * np.sin(0.7) * DT, 0.7 - 1.2 * DT]
    np.testing.assert_allclose(res.states[0], expect)
    np.testing.assert_allclose(res.xdot[0], [0.15 * np.cos(0.7), 0.15 * np.sin(0.7), -1.2])


def test_heading_wraps_and_xdot_measures_the_true_turn():
    w = World(["r"], [UNI], [np.array([0.0, 0.0, 3.1])])
    res = w.step(np.array([[0.0, 3.6]]), DT)
    assert -np.pi < w.states[0][2] <= np.pi
    assert w.states[0][2] == pytest.approx(3.1 + 3.6 * DT - 2 * np.pi)
    assert res.xdot[0][2] == pytest.approx(3.6)


@given(st.floats(-50, 50, allow_nan=False))
def test_wrap_angle_range_and_equivalence(a):
    w = wrap_angle(a)
    assert -np.pi < w <= np.pi
    assert np.cos(w) == pytest.approx(np.cos(a), abs=1e-9) and np.sin(w) == pytest.approx(np.sin(a), abs=1e-9)


def test_disturbance_only_inside_region_and_on_named_kinds():
    u = np.array([0.1, 0.5])
    inside_uni = np.array([0.5, 0.0, 0.0])
    outside_uni = np.array([-0.5, 0.0, 0.0])
    np.testing.assert_allclose(disturbed_input(UNI, inside_uni, u, [REGION]), [0.12, 0.5])
    np.testing.assert_allclose(disturbed_input(UNI, outside_uni, u, [REGION]), u)
    # Same place, but the region names only unicycles: the quadcopter is untouched.
    np.testing.assert_allclose(disturbed_input(SI, np.array([0.5, 0.0]), u, [REGION]), u)
    si_region = DisturbanceRegion(0.0, 1.0, -0.5, 0.5, a=0.2, affects=("single_integrator",))
    np.testing.assert_allclose(disturbed_input(SI, np.array([0.5, 0.0]), u, [si_region]), [0.3, 0.5])
    np.testing.assert_allclose(disturbed_input(UNI, inside_uni, u, [si_region]), u)


def test_disturbance_scales_with_cos_theta():
    u = np.array([0.1, 0.0])
    for theta, dv in [(0.0, 0.02), (np.pi / 2, 0.0), (np.pi, -0.02), (np.pi / 3, 0.01)]:
        x = np.array([0.5, 0.0, theta])
        x[:2] -= UNI.l_p * np.array([np.cos(theta), np.sin(theta)])  # keep p at (0.5, 0)
        assert disturbed_input(UNI, x, u, [REGION])[0] == pytest.approx(0.1 + dv)


def test_membership_is_decided_on_the_output_point():
    # Centre just outside the region (x = -0.02), look-ahead point p inside (x = +0.03).
    x = np.array([-0.02, 0.0, 0.0])
    assert disturbed_input(UNI, x, np.zeros(2), [REGION])[0] == pytest.approx(0.02)
    x = np.array([-0.02, 0.0, np.pi])  # facing away: p at -0.07, outside
    assert disturbed_input(UNI, x, np.zeros(2), [REGION])[0] == 0.0


def test_saturation_before_disturbance_and_learner_label():
    theta = 0.4
    w = World(["r"], [UNI], [np.array([0.5, 0.0, theta])], regions=[REGION])
    x0 = w.states[0].copy()
    res = w.step(np.array([[1.0, -10.0]]), DT)
    np.testing.assert_allclose(res.u_applied[0], [0.2, -3.6])
    np.testing.assert_allclose(res.u_disturbed[0], [0.2 + 0.02 * np.cos(theta), -3.6])
    # The learner's label y = xdot - f - g u_applied is exactly the disturbance g (u_d - u).
    y = res.xdot[0] - UNI.f(x0) - UNI.g(x0) @ res.u_applied[0]
    np.testing.assert_allclose(y, 0.02 * np.cos(theta) * np.array([np.cos(theta), np.sin(theta), 0.0]), atol=1e-12)


def test_strong_disturbance_cancels_top_speed():
    # Experiment 2: a = 0.2 against a ground robot heading -x at full speed.
    region = DisturbanceRegion(-1.0, 1.0, -1.0, 1.0, a=0.2)
    w = World(["r"], [UNI], [np.array([0.0, 0.0, np.pi])], regions=[region])
    for _ in range(50):
        w.step(np.array([[0.2, 0.0]]))
    np.testing.assert_allclose(w.states[0][:2], [0.0, 0.0], atol=1e-12)


def test_mixed_world_is_deterministic_and_keeps_state_lengths():
    def run():
        w = World(["r", "q"], [UNI, SI], [np.array([0.2, 0.1, 0.3]), np.array([0.4, 0.0])], regions=[REGION])
        rng = np.random.default_rng(3)
        for _ in range(40):
            w.step(rng.uniform(-0.3, 0.3, size=(2, 2)))
        return w.states

    a, b = run(), run()
    assert [x.shape for x in a] == [(3,), (2,)]
    for xa, xb in zip(a, b):
        np.testing.assert_array_equal(xa, xb)


def test_world_rejects_bad_shapes_and_nan():
    with pytest.raises(ValueError):
        World(["r"], [UNI], [np.zeros(2)])
    w = World(["r", "q"], [UNI, SI], [np.zeros(3), np.ones(2)])
    with pytest.raises(ValueError):
        w.step(np.zeros((2, 3)))
    with pytest.raises(ValueError):
        w.step(np.array([[np.nan, 0.0], [0.0, 0.0]]))


def test_count_violations():
    models = [SI, SI, SI]
    # the third robot's centre is inside, its body not (0.03 m from the wall, radius 0.055)
    states = [np.array([0.0, 0.0]), np.array([0.1, 0.0]), np.array([1.57, 0.0])]
    u = np.array([[0.2 + 1e-10, 0.0], [0.2 + 1e-6, 0.0], [np.nan, 0.0]])
    v = count_violations(models, states, u)
    assert v["collisions"] == 1 and v["out_of_arena"] == 1
    assert v["limit_violations"] == 2 and v["nonfinite"] == 1
    assert v["min_distance"]["output_points"] == v["min_distance"]["centres"] == pytest.approx(0.1)
    assert v["min_distance"]["body_clearance"] == pytest.approx(0.1 - 2 * SI.body_radius)


def test_violations_are_of_the_bodies_not_the_output_points():
    """Two unicycles backed into each other: output points 0.2 m apart (clear of a diameter), centres 0.1 m
    (their bodies overlap); one with its output point inside the arena and its body across the wall."""
    models = [UNI, UNI, UNI]
    states = [np.array([-0.05, 0.0, np.pi]), np.array([0.05, 0.0, 0.0]), np.array([1.58, 0.5, np.pi])]
    v = count_violations(models, states)
    assert v["min_distance"]["output_points"] == pytest.approx(0.2)
    assert v["min_distance"]["centres"] == pytest.approx(0.1)
    assert v["collisions"] == 1 and v["out_of_arena"] == 1


def test_monitor_accumulates():
    mon = SafetyMonitor()
    models = [UNI, SI]
    mon.update(models, [np.array([0.0, 0.0, 0.0]), np.array([0.5, 0.0])], np.zeros((2, 2)))
    mon.update(models, [np.array([0.0, 0.0, 0.0]), np.array([0.1, 0.0])], np.zeros((2, 2)))
    t = mon.totals
    assert t["steps"] == 2 and t["collisions"] == 1 and t["out_of_arena"] == 0
    # the unicycle's output point is 0.05 m ahead of its centre, at (0.05, 0): on the quadcopter's 0.1
    assert t["min_distance"] == {
        "output_points": pytest.approx(0.05),
        "centres": pytest.approx(0.1),
        "body_clearance": pytest.approx(-0.01),
    }


@given(st.floats(-np.pi, np.pi), st.floats(-0.2, 0.2), st.floats(-3.6, 3.6))
def test_output_point_moves_within_the_filter_margin_of_its_nominal_velocity(theta, v, omega):
    # What the safety filter's disturbance margin (0.05 m/s) must cover on exp. 1's slope:
    # the slope moves p along the heading by a cos(theta) (|.| <= a = 0.02), and the Euler
    # step of the heading bends p off J u by l_p |e^{i omega dt} - 1 - i omega dt| / dt <= 0.011.
    x = UNI.state_from_output(np.array([0.5, 0.0]), theta)
    w = World(["r"], [UNI], [x], regions=[REGION])
    res = w.step(np.array([[v, omega]]), DT)
    p_dot = (UNI.output(res.states[0]) - UNI.output(x)) / DT
    nominal = UNI.output_jacobian(x) @ UNI.g(x) @ res.u_applied[0]
    push = 0.02 * np.cos(theta) * np.array([np.cos(theta), np.sin(theta)])
    phi = omega * DT
    euler = UNI.l_p * abs(np.exp(1j * phi) - 1 - 1j * phi) / DT
    np.testing.assert_allclose(np.linalg.norm(p_dot - nominal - push), euler, atol=1e-12)
    assert euler <= 0.011 and np.linalg.norm(push) <= 0.02 + 1e-12


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(n=st.integers(2, 150), spread=st.floats(0.05, 3.0), seed=st.integers(0, 2**32 - 1))
def test_a_large_team_is_measured_on_its_near_pairs_exactly_as_on_all_pairs(n, spread, seed, monkeypatch):
    import mrta.sim.world as world

    rng = np.random.default_rng(seed)
    models = [Unicycle() if k % 3 else SingleIntegrator() for k in range(n)]
    states = [np.array([*rng.uniform(-spread, spread, 2), rng.uniform(-np.pi, np.pi)]) for _ in range(n)]
    states = [x if isinstance(m, Unicycle) else x[:2] for m, x in zip(models, states)]
    monkeypatch.setattr(world, "ALL_PAIRS_UP_TO", 1)
    near = count_violations(models, states)
    monkeypatch.setattr(world, "ALL_PAIRS_UP_TO", 10**9)
    assert near == count_violations(models, states)
