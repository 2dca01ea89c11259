"""The team's batch maps and physics (mrta.sim.team_maps, mrta.sim.team_physics) against the kinds' own float
methods and mrta.sim.dynamics.true_step robot by robot: the same bits, over mixed kinds and parameters, random
states and headings at and around +-pi, 0 and far outside (-pi, pi]."""

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from mrta.sim.dynamics import DisturbanceRegion, true_step
from mrta.sim.isolation import Parked
from mrta.sim.kinds import SingleIntegrator, Unicycle
from mrta.sim.team_maps import groups, team_maps
from mrta.sim.team_physics import true_steps

PI = math.pi
coord = st.floats(-3.0, 3.0, allow_nan=False) | st.sampled_from([0.0, -0.0, 1e-300, -1.6, 1.0])
angle = st.floats(-40.0, 40.0, allow_nan=False) | st.sampled_from(
    [PI, -PI, math.nextafter(PI, 0), math.nextafter(-PI, 0), 0.0, -0.0, 2 * PI, -2 * PI, 1e-17, 3 * PI]
)
uni = st.builds(
    Unicycle, st.sampled_from([0.0125, 0.05, 0.2]), st.sampled_from([0.01, 0.2, 0.3]), st.sampled_from([0.18, 3.6])
)
si = st.builds(SingleIntegrator, st.sampled_from([0.01, 0.2, 0.3]))


@st.composite
def robot(draw, parked=False):
    kinds = [uni, si, st.just(Parked("unicycle"))] if parked else [uni, si]
    m = draw(st.one_of(kinds))
    x = [draw(coord), draw(coord)] + ([draw(angle)] if m.n_state == 3 else [])
    return m, np.array(x)


team = st.lists(robot(parked=True), min_size=0, max_size=12)
inputs = st.floats(-5.0, 5.0, allow_nan=False) | st.sampled_from([0.0, -0.0, 0.2, -0.2, 3.6])


def bits(a) -> bytes:
    """The float bits of a, every NaN as one (a NaN's sign bit is the SIMD loop's, not a value)."""
    a = np.array(a, dtype=float)
    a[np.isnan(a)] = np.nan
    return a.tobytes()


@settings(max_examples=200)
@given(team)
def test_team_maps_are_the_kinds_float_maps_bit_for_bit(robots):
    models, states = [m for m, _ in robots], [x for _, x in robots]
    maps = team_maps(models, states)
    assert maps is not None
    for i, (m, x) in enumerate(robots):
        xl = x.tolist()
        (J, c), (K, k) = m.point_map(xl), m.centre_map(xl)
        assert bits(maps.p[i]) == bits(m.point(xl)) and bits(maps.centre[i]) == bits(m.centre(xl))
        assert bits(maps.J[i].ravel()) == bits(J) and bits(maps.c[i]) == bits(c)
        assert bits(maps.K[i].ravel()) == bits(K) and bits(maps.k[i]) == bits(k)


@given(team, st.integers(0, 11), st.sampled_from([math.inf, -math.inf, math.nan]))
def test_a_state_not_finite_leaves_the_maps_to_the_caller(robots, at, bad):
    if not robots:
        return
    models, states = [m for m, _ in robots], [x.copy() for _, x in robots]
    states[at % len(states)][-1] = bad
    assert team_maps(models, states) is None


def test_groups_are_by_equal_model_in_order_and_follow_a_new_team():
    a, b = Unicycle(), SingleIntegrator()
    got = groups([a, b, Unicycle(), b])
    assert [g.model for g in got] == [a, b] and [g.idx.tolist() for g in got] == [[0, 2], [1, 3]]
    assert [g.idx.tolist() for g in groups([b, Unicycle(l_p=0.1)])] == [[0], [1]]  # not the last call's


regions = st.lists(
    st.builds(
        lambda x0, y0, w, h, a, aff: DisturbanceRegion(x0, x0 + w, y0, y0 + h, a, aff),
        coord,
        coord,
        st.floats(0.0, 4.0),
        st.floats(0.0, 4.0),
        st.floats(-0.3, 0.3),
        st.sampled_from([("unicycle",), ("single_integrator",), ("unicycle", "single_integrator"), ()]),
    ),
    max_size=3,
)


@settings(max_examples=300)
@given(st.lists(robot(), min_size=0, max_size=12), regions, st.data(), st.sampled_from([0.033, 0.05, 1.0]))
def test_true_steps_is_true_step_robot_by_robot_bit_for_bit(robots, regs, data, dt):
    models, states = [m for m, _ in robots], [x for _, x in robots]
    u = np.array([[data.draw(inputs), data.draw(inputs)] for _ in robots], dtype=float).reshape(len(robots), 2)
    xs, xdots, u_app, u_d = true_steps(models, states, u, dt, regs)
    for i, (m, x) in enumerate(robots):
        ref = true_step(m, x.tolist(), u[i].tolist(), dt, regs)
        assert bits(xs[i]) == bits(ref.x) and bits(xdots[i]) == bits(ref.xdot)
        assert bits(u_app[i]) == bits(ref.u) and bits(u_d[i]) == bits(ref.u_d)


def _violations_robot_by_robot(models, states, u, arena):
    """count_violations' per-robot counts in plain loops (its pairs' distances are numpy's either way)."""
    out = limits = nonfinite = 0
    for m, x, ui in zip(models, states, u.tolist()):
        xl = x.tolist()
        p, c = m.point(xl), m.centre(xl)
        out += not arena.contains(c, m.body_radius)
        lim0, lim1 = m.input_limits
        limits += not (abs(ui[0]) <= lim0 + 1e-9 and abs(ui[1]) <= lim1 + 1e-9)
        nonfinite += not all(map(math.isfinite, (*p, *ui)))
    return {"out_of_arena": out, "limit_violations": limits, "nonfinite": nonfinite}


@settings(max_examples=200)
@given(team, st.data())
def test_count_violations_counts_robot_by_robot(robots, data):
    from mrta.sim.world import Arena, count_violations

    models, states = [m for m, _ in robots], [x for _, x in robots]
    u = np.array([[data.draw(inputs | st.just(math.nan)), data.draw(inputs)] for _ in robots]).reshape(-1, 2)
    got = count_violations(models, states, u, Arena())
    assert {k: got[k] for k in ("out_of_arena", "limit_violations", "nonfinite")} == _violations_robot_by_robot(
        models, states, u, Arena()
    )


odd_model = st.sampled_from(
    [Unicycle(l_p=0.0), Unicycle(v_max=0.0), Unicycle(omega_max=math.inf), SingleIntegrator(-1.0), Unicycle(l_p=1e-6)]
)
odd_value = st.sampled_from([math.inf, -math.inf, math.nan, 2e6, -1e6, 1e6, 1e300])


@settings(max_examples=300)
@given(team, st.lists(st.tuples(st.integers(0, 11), odd_value, st.integers(0, 2)), max_size=3), st.data())
def test_unsound_team_is_unsound_robot_by_robot(robots, odd, data):
    from mrta.sim.isolation import unsound, unsound_team

    models, states = [m for m, _ in robots], [x.copy() for _, x in robots]
    for at, v, entry in odd if robots else ():
        x = states[at % len(states)]
        x[entry % len(x)] = v
        if data.draw(st.booleans()):
            size = len(x)
            models[at % len(models)] = data.draw(odd_model.filter(lambda m, size=size: m.n_state == size))
    ref = {i: why for i, (m, x) in enumerate(zip(models, states)) if (why := unsound(m, x)) is not None}
    assert unsound_team(models, states) == ref


@settings(max_examples=200)
@given(team, st.sampled_from([0.0, 0.05, 0.1, 0.2]))
def test_output_maps_and_wall_margins_are_robot_by_robot(robots, margin):
    from mrta.sim.filter_rows import wall_margin
    from mrta.sim.team_rows import output_maps, wall_margins

    models, states = [m for m, _ in robots], [x for _, x in robots]
    p, J, c = output_maps(models, states)
    for i, (m, x) in enumerate(robots):
        (Ji, ci), pi = m.point_map(x.tolist()), m.point(x.tolist())
        assert bits(p[i]) == bits(pi) and bits(J[i].ravel()) == bits(Ji) and bits(c[i]) == bits(ci)
    ref = [wall_margin(margin, m, x.tolist(), q) for m, x, q in zip(models, states, p.tolist())]
    assert bits(wall_margins(margin, models, states, p)) == bits(ref)
