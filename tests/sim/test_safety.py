import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from scipy.optimize import minimize

from mrta.sim.filter_rows import BODY_MARGIN
from mrta.sim.robots import SingleIntegrator, Unicycle
from mrta.sim.safety import create_safety_filter
from mrta.sim.world import DT, ROBOT_DIAMETER, Arena, DisturbanceRegion, SafetyMonitor, World

UNI, SI = Unicycle(), SingleIntegrator()
ARENA = Arena()
FILTER = create_safety_filter()
MARGIN, BAND, R = 0.05, 0.08, 0.17  # the defaults: disturbance margin per robot, its fade band, safety radius
BODY = 2 * 0.055 + 0.01 + 0.1 / 5.0  # centres: two GRITSbot radii, 1 cm, the robot filter's tolerance / gain
STEEP_FILTER = create_safety_filter(boundary_disturbance={"unicycle": 0.2})  # as exp. 2's scenario builds it


def pair_margin(dist, n_robots=2):
    """The default rows' margin in the units of h': 2 ||e|| (d_i + d_j) * weight(||e|| - r)."""
    return 2.0 * dist * n_robots * MARGIN * np.clip(1.0 - (dist - R) / BAND, 0.0, 1.0)


def go_to(models, states, goals, k=1.0):
    """Nominal go-to-goal on p: p' = k (goal - p), mapped through J^-1 and saturated."""
    u = np.zeros((len(models), 2))
    for i, (m, x) in enumerate(zip(models, states)):
        J = m.output_jacobian(x) @ m.g(x)
        u[i] = np.clip(np.linalg.solve(J, k * (goals[i] - m.output(x))), -m.u_max, m.u_max)
    return u


def run(world, command, steps=300, filt=FILTER):
    """Close the loop through the filter; return the monitor and the filter's infos."""
    mon, infos = SafetyMonitor(), []
    for _ in range(steps):
        u, info = filt(world.models, world.states, command(world))
        infos.append(info)
        mon.update(world.models, world.states, u)
        world.step(u, DT)
    mon.update(world.models, world.states)
    return mon.totals, infos


def assert_safe(totals):
    assert totals["collisions"] == 0 and totals["out_of_arena"] == 0
    assert totals["limit_violations"] == 0 and totals["nonfinite"] == 0
    assert totals["min_distance"]["body_clearance"] >= 0.0  # centres at least the two radii apart
    assert totals["min_distance"]["output_points"] >= ROBOT_DIAMETER


def test_safe_command_is_returned_unchanged():
    models = [UNI, SI, UNI]
    states = [np.array([-1.0, 0.0, 0.3]), np.array([0.0, 0.5]), np.array([1.0, -0.5, -2.0])]
    u = np.array([[0.1, 1.0], [-0.1, 0.05], [0.2, -3.6]])
    out, info = FILTER(models, states, u)
    assert info["status"] == "ok" and not info["qp"]
    np.testing.assert_array_equal(out, u)
    # The QP itself agrees to solver tolerance.
    out_qp, info = create_safety_filter(skip_if_safe=False)(models, states, u)
    assert info["status"] == "ok" and info["qp"]
    np.testing.assert_allclose(out_qp, u, atol=1e-6)


def test_over_limit_command_is_clipped_to_the_box():
    models, states = [UNI, SI], [np.array([-1.0, 0.0, 0.0]), np.array([1.0, 0.0])]
    u = np.array([[0.5, -9.0], [0.05, -0.7]])
    out, info = FILTER(models, states, u)
    assert info["status"] == "ok"
    np.testing.assert_allclose(out, [[0.2, -3.6], [0.05, -0.2]], atol=1e-6)


def test_filter_is_pure():
    models, states = [UNI, UNI], [np.array([-0.15, 0.0, 0.0]), np.array([0.15, 0.0, np.pi])]
    u = np.array([[0.2, 0.0], [0.2, 0.0]])
    copies = [x.copy() for x in states], u.copy()
    a, _ = FILTER(models, states, u)
    b, _ = FILTER(models, states, u)
    np.testing.assert_array_equal(a, b)
    for x, x0 in zip(states, copies[0]):
        np.testing.assert_array_equal(x, x0)
    np.testing.assert_array_equal(u, copies[1])
    assert abs(a[0, 0]) < 0.2  # and the filter did act


@pytest.mark.parametrize("gap", [0.02, -0.03])
def test_active_filter_minimises_the_output_velocity_cost(gap):
    # Two unicycles just outside / inside the safety radius: compare with a generic NLP solve.
    models = [UNI, UNI]
    p0, p1 = np.array([-0.1, 0.0]), np.array([0.1, 0.0]) * (R + gap - 0.1) / 0.1
    states = [UNI.state_from_output(p0, 0.4), UNI.state_from_output(p1, 2.9)]
    u_nom = np.array([[0.2, 1.0], [0.15, -2.0]])
    out, info = create_safety_filter(skip_if_safe=False)(models, states, u_nom)
    assert info["status"] == "ok"
    p = [m.output(x) for m, x in zip(models, states)]
    J = [m.output_jacobian(x) @ m.g(x) for m, x in zip(models, states)]
    e = p[0] - p[1]
    d = np.linalg.norm(e)
    assert d == pytest.approx(R + gap)
    # Outside: the cube; inside: an escape speed of 5 /s * penetration; both less the margin.
    allowed = 100.0 * (d**2 - R**2) ** 3 / (2 * d) if gap > 0 else 5.0 * gap
    allowed -= pair_margin(d) / (2 * d)
    cost = lambda v: sum(np.sum((J[i] @ (v[2 * i : 2 * i + 2] - u_nom[i])) ** 2) for i in range(2))
    row = lambda v: 2 * d * allowed + 2 * e @ (J[0] @ v[:2] - J[1] @ v[2:])  # >= 0
    bounds = [(-0.2, 0.2), (-3.6, 3.6)] * 2
    ref = minimize(
        cost,
        np.zeros(4),
        bounds=bounds,
        constraints=[{"type": "ineq", "fun": row}],
        method="SLSQP",
        options={"ftol": 1e-14, "maxiter": 500},
    )
    assert ref.success
    assert cost(out.ravel()) == pytest.approx(ref.fun, rel=1e-4, abs=1e-9)
    assert row(out.ravel()) >= -1e-7


@pytest.mark.parametrize("kinds,offset", [((UNI, UNI), 0.0), ((UNI, UNI), 0.03), ((SI, SI), 0.0), ((UNI, SI), 0.03)])
def test_head_on_at_full_speed_never_collides(kinds, offset):
    a, b = kinds
    sa = a.state_from_output(np.array([-0.6, 0.0]), 0.0)
    sb = b.state_from_output(np.array([0.6, offset]), np.pi)
    world = World(["a", "b"], [a, b], [sa, sb])

    def full_speed(w):  # unicycles: v = v_max forward; quadcopter: full speed towards -/+ x
        u = np.zeros((2, 2))
        for i, (m, sign) in enumerate(zip(w.models, (1.0, -1.0))):
            u[i] = [m.u_max[0], 0.0] if m.kind == "unicycle" else [sign * m.u_max[0], 0.0]
        return u

    totals, infos = run(world, full_speed, steps=300)
    assert_safe(totals)
    assert totals["min_distance"]["output_points"] > 0.15  # held near the 0.17 m safety radius
    assert totals["min_distance"]["body_clearance"] >= BODY_MARGIN  # and the bodies beyond theirs
    assert all(i["status"] == "ok" for i in infos)


@pytest.mark.parametrize(
    "model,theta,goal",
    [
        (UNI, 0.0, [5.0, 0.0]),
        (UNI, -2.5, [-5.0, -4.0]),
        (SI, 0.0, [5.0, -5.0]),
    ],
)
def test_robot_driven_at_a_wall_stays_in_the_arena(model, theta, goal):
    world = World(["r"], [model], [model.state_from_output(np.array([0.8, 0.3]), theta)])
    totals, infos = run(world, lambda w: go_to(w.models, w.states, [np.array(goal)], k=10.0), 300)
    assert_safe(totals)
    p = world.outputs()[0]
    assert ARENA.contains(p, margin=ROBOT_DIAMETER / 2 - 1e-6)
    assert all(i["status"] == "ok" for i in infos)


def test_nan_inputs_stop_only_their_robot():
    """A non-finite nominal input is filtered from zero; a non-finite or absurd state stops its robot, left out
    (tests/sim/test_isolation.py attacks this from every side)."""
    models, states = [UNI, SI], [np.array([0.0, 0.0, 0.0]), np.array([0.5, 0.0])]
    out, info = FILTER(models, states, np.array([[np.nan, 0.0], [0.1, 0.0]]))
    assert info["status"] == "ok" and np.all(out[0] == 0.0) and out[1, 0] > 0.0
    out, info = FILTER(models, [np.array([0.0, np.inf, 0.0]), states[1]], np.full((2, 2), 0.1))
    assert np.all(out[0] == 0.0) and info["isolated"] == {0: "non-finite or absurd state"}
    np.testing.assert_array_equal(out[1], FILTER([SI], [states[1]], np.full((1, 2), 0.1))[0][0])
    # Overflowing geometry (cube of a huge distance) is caught before PIQP: that robot is no robot.
    out, info = FILTER([SI], [np.array([1e120, 0.0])], np.zeros((1, 2)))
    assert np.all(np.isfinite(out)) and np.all(out == 0.0) and 0 in info["isolated"]


def test_infeasible_qp_stops_only_the_robots_it_cannot_separate():
    # Far outside the arena with the plain Robotarium rows: the wall row demands
    # an inward speed of 40 * 0.5^3 = 5 m/s against a 0.2 m/s limit.
    filt = create_safety_filter(recovery_speed=np.inf)
    out, info = filt([SI, UNI], [np.array([2.2, 0.0]), np.array([0.0, 0.0, 0.0])], np.array([[0.1, 0.0], [0.1, 0.0]]))
    assert info["status"] == "fallback" and info["qp"] and info["stopped"] == 1
    assert info["solver_status"] != "PIQP_SOLVED"
    np.testing.assert_array_equal(out[0], np.zeros(2))  # the robot outside stops
    np.testing.assert_array_equal(out[1], [0.1, 0.0])  # the other, 2.2 m away, is commanded as alone
    # With the default bounded recovery demand the same state is recoverable.
    out, info = FILTER([SI], [np.array([2.2, 0.0])], np.array([[0.1, 0.0]]))
    assert info["status"] == "ok" and out[0, 0] <= -0.05 + 1e-6


def test_wrong_shapes_raise_before_piqp():
    with pytest.raises(ValueError):
        FILTER([UNI, SI], [np.zeros(3), np.zeros(2)], np.zeros((2, 3)))
    with pytest.raises(ValueError):
        FILTER([UNI, SI], [np.zeros(2), np.zeros(2)], np.zeros((2, 2)))
    with pytest.raises(ValueError):
        FILTER([UNI], [np.zeros(3), np.zeros(2)], np.zeros((1, 2)))


def random_team(rng, n):
    """n robots of both kinds at random positions that start outside each other's safety radius."""
    pts = []
    while len(pts) < n:
        q = rng.uniform([-1.4, -0.8], [1.4, 0.8])
        if all(np.linalg.norm(q - r) > 0.2 for r in pts):
            pts.append(q)
    models = [UNI if i % 2 == 0 else SI for i in range(n)]
    states = [m.state_from_output(q, rng.uniform(-np.pi, np.pi)) for m, q in zip(models, pts)]
    goals = [rng.uniform([-1.5, -0.9], [1.5, 0.9]) for _ in range(n)]
    return models, states, goals


@settings(max_examples=4, deadline=None)
@given(st.integers(0, 2**32 - 1), st.integers(6, 10))
def test_random_teams_toward_random_goals_stay_safe(seed, n):
    rng = np.random.default_rng(seed)
    models, states, goals = random_team(rng, n)
    # Half the team swaps goals so that paths cross.
    goals[: n // 2] = [models[j].output(states[j]) for j in range(n - 1, n - 1 - n // 2, -1)]
    world = World([f"r{i}" for i in range(n)], models, states)
    totals, infos = run(world, lambda w: go_to(w.models, w.states, goals, k=2.0), steps=150)
    assert_safe(totals)
    assert sum(i["status"] == "fallback" for i in infos) == 0


def test_random_teams_make_progress():
    # The filter must not buy safety by freezing the team.
    rng = np.random.default_rng(7)
    models, states, goals = random_team(rng, 8)
    world = World([f"r{i}" for i in range(8)], models, states)
    start = np.linalg.norm(world.outputs() - goals, axis=1)
    totals, _ = run(world, lambda w: go_to(w.models, w.states, goals, k=2.0), steps=150)
    assert_safe(totals)
    end = np.linalg.norm(world.outputs() - goals, axis=1)
    assert end.sum() < 0.5 * start.sum()


@settings(max_examples=15, deadline=None)
@given(st.integers(0, 2**32 - 1))
def test_crowded_qp_matches_a_generic_solver(seed):
    rng = np.random.default_rng(seed)
    models = [UNI, SI, UNI]
    pts = [
        np.array([0.0, 0.0]),
        rng.uniform(0.2, 0.3) * np.array([1.0, 0.0]),
        rng.uniform(0.25, 0.3) * np.array([0.0, 1.0]),  # every pair's centres outside the body rows' 0.14 m
    ]
    states = [m.state_from_output(q, rng.uniform(-np.pi, np.pi)) for m, q in zip(models, pts)]
    u_max = np.concatenate([m.u_max for m in models])
    u_nom = rng.uniform(-1, 1, size=(3, 2)) * u_max.reshape(3, 2)
    out, info = create_safety_filter(skip_if_safe=False)(models, states, u_nom)
    assert info["status"] == "ok"
    p = [m.output(x) for m, x in zip(models, states)]
    J = [m.output_jacobian(x) @ m.g(x) for m, x in zip(models, states)]
    cost = lambda v: sum(np.sum((J[i] @ (v[2 * i : 2 * i + 2] - u_nom[i])) ** 2) for i in range(3))
    cons = []
    for a in range(3):
        for b in range(a + 1, 3):
            e = p[a] - p[b]
            h = e @ e - R**2
            cons.append(
                {
                    "type": "ineq",
                    "fun": lambda v, a=a, b=b, e=e, h=h: (
                        100.0 * h**3
                        - pair_margin(np.linalg.norm(e))
                        + 2 * e @ (J[a] @ v[2 * a : 2 * a + 2] - J[b] @ v[2 * b : 2 * b + 2])
                    ),
                }
            )
    # the body rows, on the centres (x, y of both kinds' states), moved by v along the heading or by u itself
    for a in range(3):
        for b in range(a + 1, 3):
            e = states[a][:2] - states[b][:2]
            h = e @ e - BODY**2
            cons.append(
                {
                    "type": "ineq",
                    "fun": lambda v, a=a, b=b, e=e, h=h: (
                        100.0 * h**3  # outside its barrier: no margin (it applies inside only)
                        + 2 * e @ (centre_velocity(a, v) - centre_velocity(b, v))
                    ),
                }
            )

    def centre_velocity(i, v):
        ui = v[2 * i : 2 * i + 2]
        return ui[0] * np.array([np.cos(states[i][2]), np.sin(states[i][2])]) if models[i] is UNI else ui

    ref = minimize(
        cost,
        np.zeros(6),
        bounds=list(zip(-u_max, u_max)),
        constraints=cons,
        method="SLSQP",
        options={"ftol": 1e-15, "maxiter": 1000},
    )
    assert cost(out.ravel()) <= ref.fun + 1e-7
    assert all(c["fun"](out.ravel()) >= -1e-7 for c in cons)
    assert np.all(np.abs(out.ravel()) <= u_max)


def test_magnitude_limits_and_linear_gain():
    filt = create_safety_filter(magnitude_limits={"unicycle": [0.1, 1.0]}, cubic=False, barrier_gain=10.0)
    out, _ = filt([UNI, SI], [np.zeros(3), np.array([1.0, 0.5])], np.array([[0.2, 3.0], [0.2, 0.2]]))
    np.testing.assert_allclose(out, [[0.1, 1.0], [0.2, 0.2]], atol=1e-6)
    world = World(["a", "b"], [UNI, UNI], [np.array([-0.6, 0.0, 0.0]), np.array([0.6, 0.0, np.pi])])
    totals, _ = run(world, lambda w: np.array([[0.2, 0.0], [0.2, 0.0]]), steps=200, filt=filt)
    assert_safe(totals)


# ---- disturbances the filter is not told about ------------------------------------------------
# The world applies the paper's slope u_d = u + a cos(theta) [1, 0] to unicycles; the filter
# only knows its default margin (0.05 m/s per robot) and escalating recovery inside a barrier.

SLOPE = DisturbanceRegion(-1.6, -0.3, -1.0, 1.0, a=0.02)  # exp. 1: can be overcome
STEEP = DisturbanceRegion(-0.5, 1.6, 0.15, 1.0, a=0.2)  # exp. 2: cancels v_max, reaches two walls
OLD_ROWS = dict(disturbance_margin=0.0, recovery_gain=0.0, recovery_speed=0.05)  # the filter before


def test_margin_fades_out_and_is_set_per_kind():
    still = np.zeros((2, 2))
    # Beyond the band (clearance > 0.08 m) a parked pair is left alone, without a QP.
    out, info = FILTER([SI, SI], [np.array([0.0, 0.0]), np.array([R + BAND + 0.01, 0.0])], still)
    assert not info["qp"] and np.all(out == 0.0)
    # Inside it the pair is pushed apart at the faded margin, shared equally.
    gap = 0.04
    out, info = FILTER([SI, SI], [np.array([0.0, 0.0]), np.array([R + gap, 0.0])], still)
    d = R + gap
    need = 2 * MARGIN * (1 - gap / BAND) - 100.0 * (d**2 - R**2) ** 3 / (2 * d)
    np.testing.assert_allclose(out, [[-need / 2, 0.0], [need / 2, 0.0]], atol=1e-7)
    # Per kind: only the unicycle's margin counts, and a kind not named gets none.
    filt = create_safety_filter(disturbance_margin={"unicycle": MARGIN})
    out, _ = filt([SI, SI], [np.array([0.0, 0.0]), np.array([R + gap, 0.0])], still)
    assert np.all(out == 0.0)
    with pytest.raises(ValueError):
        create_safety_filter(disturbance_margin=-0.01)
    with pytest.raises(ValueError):
        create_safety_filter(margin_band=0.0)


def test_parked_robots_on_a_slope_are_not_pushed_into_each_other():
    # exp. 1's deadlock: two unicycles the allocator holds still (v = 0), facing each other
    # across 0.2 m on the slope; the slope moves each along its heading at a cos(theta).
    th = 1.437
    states = [UNI.state_from_output(np.array([-0.534, 0.1]), -th), UNI.state_from_output(np.array([-0.534, -0.1]), th)]
    parked = lambda w: np.array([[0.0, -0.0005], [0.0, 0.0005]])
    world = World(["a", "b"], [UNI, UNI], states, [SLOPE])
    totals, infos = run(world, parked, steps=1500)
    assert_safe(totals)
    assert totals["min_distance"]["output_points"] >= R - 1e-3  # the margin keeps them out of the safety radius
    assert all(i["status"] == "ok" for i in infos)
    # The plain rows allow ~zero approach at the radius and ask ~1e-3 m/s back inside it:
    # the 2 * 0.02 * cos(1.437) * sin(1.437) = 5 mm/s relative push walks them together.
    world = World(["a", "b"], [UNI, UNI], states, [SLOPE])
    totals, _ = run(world, parked, steps=1500, filt=create_safety_filter(**OLD_ROWS))
    assert totals["collisions"] > 0


def test_unicycles_driven_at_each_other_on_a_slope_never_collide():
    # Converging at +-45 deg, where the slope's relative push is largest (a = 0.02 m/s).
    top = UNI.state_from_output(np.array([-1.0, 0.35]), -np.pi / 4)
    bottom = UNI.state_from_output(np.array([-1.0, -0.35]), np.pi / 4)
    world = World(["a", "b"], [UNI, UNI], [top, bottom], [SLOPE])
    at_each_other = lambda w: go_to(w.models, w.states, [w.outputs()[1], w.outputs()[0]], k=10.0)
    totals, infos = run(world, at_each_other, steps=600)
    assert_safe(totals)
    assert totals["min_distance"]["output_points"] >= R - 1e-3
    assert all(i["status"] == "ok" for i in infos)


def test_parked_block_of_four_and_a_robot_at_the_wall_on_a_slope():
    # Four unicycles parked 0.19 m apart on a square, each heading so the slope pushes it
    # inwards, and one parked by the top wall heading up-right (pushed 0.01 m/s at the wall).
    c, s = np.array([-1.0, 0.0]), 0.095
    pts = [c + [-s, s], c + [s, s], c + [s, -s], c + [-s, -s], np.array([-1.0, 0.88])]
    ths = [-np.pi / 4, -3 * np.pi / 4, 3 * np.pi / 4, np.pi / 4, np.pi / 4]
    states = [UNI.state_from_output(q, th) for q, th in zip(pts, ths)]
    parked = lambda w: np.zeros((5, 2))
    world = World(list("abcde"), [UNI] * 5, states, [SLOPE])
    totals, infos = run(world, parked, steps=1500)
    assert_safe(totals)
    assert all(i["status"] == "ok" for i in infos)
    world = World(list("abcde"), [UNI] * 5, states, [SLOPE])
    totals, _ = run(world, parked, steps=1500, filt=create_safety_filter(**OLD_ROWS))
    assert totals["collisions"] > 0  # (the wall robot's body stays in: its wall clearance is the body's too)


def test_unicycle_on_a_steep_slope_is_held_at_the_wall():
    # exp. 2: facing its task uphill (-x) at half speed, the slope (a = 0.2 = v_max) carries the
    # ground robot back to the right wall, where only v = v_max holds it. The margin alone
    # (0.05) would not: the filter must escalate to the robot's top speed inside the barrier.
    world = World(["g"], [UNI], [np.array([1.2, 0.5, np.pi])], [STEEP])
    totals, infos = run(world, lambda w: np.array([[0.1, 0.0]]), steps=900)
    assert all(i["status"] == "ok" for i in infos)
    assert world.outputs()[0, 0] < ARENA.x_max - 0.02  # the escalation holds its output point (its body is 2 cm out)
    # told the slope's bound (as the scenario tells it), the wall rows hold the body too
    world = World(["g"], [UNI], [np.array([1.2, 0.5, np.pi])], [STEEP])
    totals, infos = run(world, lambda w: np.array([[0.1, 0.0]]), steps=900, filt=STEEP_FILTER)
    assert_safe(totals)
    assert all(i["status"] == "ok" for i in infos)
    assert world.outputs()[0, 0] < ARENA.x_max - 0.02
    world = World(["g"], [UNI], [np.array([1.2, 0.5, np.pi])], [STEEP])
    totals, _ = run(world, lambda w: np.array([[0.1, 0.0]]), steps=900, filt=create_safety_filter(**OLD_ROWS))
    assert totals["out_of_arena"] > 0


@pytest.mark.parametrize("theta,goal", [(np.pi / 4, [5.0, 5.0]), (np.pi / 4, [0.8, 5.0]), (0.0, [5.0, 0.6])])
def test_unicycle_driven_at_a_wall_on_a_steep_slope_stays_in(theta, goal):
    # Driven at the top/right wall (and the corner) while the slope adds up to 0.2 m/s on top.
    world = World(["g"], [UNI], [UNI.state_from_output(np.array([0.8, 0.5]), theta)], [STEEP])
    totals, infos = run(world, lambda w: go_to(w.models, w.states, [np.array(goal)], k=10.0), 600, STEEP_FILTER)
    assert_safe(totals)
    assert all(i["status"] == "ok" for i in infos)


def test_quadcopter_driven_at_a_unicycle_sliding_down_a_steep_slope():
    # The ground robot (v = 0) slides downhill at 0.2 m/s towards a quadcopter (unaffected)
    # that is commanded straight at it: a relative push of 0.2 against a margin of 0.1.
    g = UNI.state_from_output(np.array([0.2, 0.5]), np.pi)
    q = np.array([0.9, 0.5])
    world = World(["g", "q"], [UNI, SI], [g, q], [STEEP])
    at_it = lambda w: np.vstack([[0.0, 0.0], go_to([SI], [w.states[1]], [w.outputs()[0]], k=10.0)])
    totals, infos = run(world, at_it, steps=600)
    assert_safe(totals)
    assert all(i["status"] == "ok" for i in infos)
    world = World(["g", "q"], [UNI, SI], [g, q], [STEEP])
    totals, _ = run(world, at_it, steps=600, filt=create_safety_filter(**OLD_ROWS))
    assert totals["collisions"] > 0


# --- one robot's own filter (the agent's): the PIQP reference and the closed form agents run ---------------

from mrta.sim import robot_filter, robot_reference  # noqa: E402 (this section's own imports)

ROBOT_FILTERS = {"piqp": robot_reference.create_robot_filter, "exact": robot_filter.create_robot_filter}


def _others(models, states, u, w, i):
    """What robot i hears of the others: their states, output-point velocities w and centre velocities K u."""
    centre = [np.reshape(m.centre_map(x.tolist())[0], (2, 2)) @ uj for m, x, uj in zip(models, states, u)]
    return [(models[j], states[j], w[j], centre[j]) for j in range(len(models)) if j != i]


@pytest.mark.parametrize("impl", ROBOT_FILTERS)
@settings(max_examples=40, deadline=None)
@given(st.integers(0, 10_000), st.integers(2, 6))
def test_robot_filter_passes_the_team_filters_commands_bit_for_bit(impl, seed, n):
    """Whatever the team filter sent, computed from the same states, comes back unchanged at every robot.

    Its answers, that is: drawn robots already closer than the safety radius make its QP infeasible, and the
    stop it falls back to (status "fallback") is no answer of its rows; each robot's own filter then moves it
    apart instead, which is right (seed 559, n 3: robots 0.10 m apart)."""
    filt = ROBOT_FILTERS[impl]()
    rng = np.random.default_rng(seed)
    models = [UNI if k % 2 else SI for k in range(n)]
    states = [
        m.state_from_output(rng.uniform([-1.4, -0.8], [1.4, 0.8]), rng.uniform(-np.pi, np.pi))
        if m is UNI
        else rng.uniform([-1.4, -0.8], [1.4, 0.8])
        for m in models
    ]
    goals = [rng.uniform([-1.5, -0.9], [1.5, 0.9]) for _ in models]
    u, team = FILTER(models, states, go_to(models, states, goals, k=5.0))
    assume(team["status"] == "ok")
    w = [m.output_jacobian(x) @ m.g(x) @ ui for m, x, ui in zip(models, states, u)]
    for i, (m, x) in enumerate(zip(models, states)):
        got, info = filt(m, x, u[i], _others(models, states, u, w, i))
        assert np.array_equal(got, u[i]) and not info["corrected"], (i, got, u[i])


@pytest.mark.parametrize("impl", ROBOT_FILTERS)
@pytest.mark.parametrize("kinds", [(UNI, UNI), (SI, SI), (UNI, SI)])
def test_robot_filters_alone_stop_a_commanded_collision(kinds, impl):
    """No team filter: both robots commanded straight at each other at full speed (a hostile allocator);
    each robot's own filter, knowing the other only by its measured velocity, keeps them apart."""
    filt = ROBOT_FILTERS[impl]()
    a, b = kinds
    xa = a.state_from_output(np.array([-0.5, 0.0]), 0.0) if a is UNI else np.array([-0.5, 0.0])
    xb = b.state_from_output(np.array([0.5, 0.01]), np.pi) if b is UNI else np.array([0.5, 0.01])
    world = World(["a", "b"], [a, b], [xa, xb])
    mon = SafetyMonitor()
    pdot = cdot = [np.zeros(2), np.zeros(2)]
    corrected = 0
    for _ in range(300):
        p = world.outputs()
        nominal = go_to(world.models, world.states, [p[1], p[0]], k=10.0)  # each at the other
        u = np.zeros((2, 2))
        for i in range(2):
            j = 1 - i
            u[i], info = filt(
                world.models[i], world.states[i], nominal[i], [(world.models[j], world.states[j], pdot[j], cdot[j])]
            )
            corrected += info["corrected"]
        mon.update(world.models, world.states, u)
        before, centres = world.outputs(), [np.array(m.centre(x.tolist())) for m, x in zip(world.models, world.states)]
        world.step(u, DT)
        pdot = list((world.outputs() - before) / DT)  # what each hears: the other's measured velocities
        cdot = [(np.array(m.centre(x.tolist())) - c) / DT for m, x, c in zip(world.models, world.states, centres)]
    mon.update(world.models, world.states)
    assert_safe(mon.totals)
    assert corrected > 0


@pytest.mark.parametrize("impl", ROBOT_FILTERS)
def test_robot_filter_keeps_a_robot_commanded_out_of_the_arena_inside_on_a_steep_slope(impl):
    world = World(["g"], [UNI], [UNI.state_from_output(np.array([1.2, 0.5]), 0.0)], [STEEP])
    filt = ROBOT_FILTERS[impl](boundary_disturbance={"unicycle": 0.2})
    mon = SafetyMonitor()
    for _ in range(600):
        u, _ = filt(UNI, world.states[0], np.array([0.2, 0.0]))  # full speed at the right wall
        u = np.asarray(u)[None]
        mon.update(world.models, world.states, u)
        world.step(u, DT)
        assert world.states[0][0] <= ARENA.x_max  # the centre, not only the look-ahead point
    assert_safe(mon.totals)


@pytest.mark.parametrize("impl", ROBOT_FILTERS)
def test_robot_filter_zero_velocity_when_it_cannot_help(impl):
    filt = ROBOT_FILTERS[impl]()
    u, info = filt(UNI, np.array([0.0, 0.0, np.nan]), np.array([0.1, 0.0]))
    assert np.array_equal(u, np.zeros(2)) and info["status"] == "fallback"
    u, info = filt(SI, np.array([0.0, 0.0]), np.array([np.inf, 0.0]))
    assert np.array_equal(u, np.zeros(2)) and info["status"] == "fallback"
    u, info = filt(SI, np.array([0.0, 0.0]), np.array([5.0, 0.0]))  # beyond its limits: the box
    assert np.allclose(u, [SI.u_max[0], 0.0]) and info["corrected"]


@pytest.mark.parametrize("goal", [[5.0, 0.5], [5.0, 5.0], [0.5, 5.0]])
def test_the_wall_rows_hold_against_the_scenarios_disturbance_bound(goal):
    """exp. 2's slope (a = 0.2, the ground robot's top speed) pushes it at the right wall while it is commanded
    there too: with the walls' margin at the known bound its centre (not only its look-ahead point) stays inside."""
    world = World(["g"], [UNI], [UNI.state_from_output(np.array([1.3, 0.5]), 0.0)], [STEEP])
    filt = create_safety_filter(boundary_disturbance={"unicycle": 0.2})
    for _ in range(900):
        u, _ = filt([UNI], world.states, go_to([UNI], world.states, [np.array(goal)], k=10.0))
        world.step(u, DT)
        assert ARENA.contains(world.states[0][:2])
