"""The allocator's per-robot terms over the whole team at once (allocator.rows.team_terms, the nominal step's
points, the native inputs, check_states) against their robot-by-robot definitions: the same bits over mixed
kinds and parameters, random states, headings at and around +-pi and far outside, and states not finite."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mrta.allocator.rows import robot_terms, team_terms
from mrta.allocator.team_solve import check_states, inputs_from_output_velocities
from mrta.sim.kinds import SingleIntegrator, Unicycle
from mrta.sim.team_maps import moved_points

PI = math.pi
coord = st.floats(-3.0, 3.0, allow_nan=False) | st.sampled_from([0.0, -0.0, 1e-300, -1.6, 1.0])
angle = st.floats(-40.0, 40.0, allow_nan=False) | st.sampled_from(
    [PI, -PI, math.nextafter(PI, 0), math.nextafter(-PI, 0), 0.0, -0.0, 2 * PI, 1e-17]
)
model = st.builds(Unicycle, st.sampled_from([0.0125, 0.05, 0.2]), st.sampled_from([0.01, 0.2])) | st.builds(
    SingleIntegrator, st.sampled_from([0.01, 0.2, 0.3])
)
speed = st.floats(-5.0, 5.0, allow_nan=False) | st.sampled_from([0.0, -0.0, 0.2, math.inf, math.nan])


@st.composite
def robot(draw):
    m = draw(model)
    return m, np.array([draw(coord), draw(coord)] + ([draw(angle)] if m.n_state == 3 else []))


team = st.lists(robot(), max_size=12)


def bits(a) -> bytes:
    """The float bits of a, every NaN as one (a NaN's sign bit is the SIMD loop's, not a value)."""
    a = np.array(a, dtype=float)
    a[np.isnan(a)] = np.nan
    return a.tobytes()


@st.composite
def spoiled(draw):
    """A team where some entries may be an infinity or NaN."""
    robots = draw(team)
    states = [x.copy() for _, x in robots]
    for _ in range(draw(st.integers(0, 2)) if robots else 0):
        x = states[draw(st.integers(0, len(states) - 1))]
        x[draw(st.integers(0, len(x) - 1))] = draw(st.sampled_from([math.inf, -math.inf, math.nan]))
    return [m for m, _ in robots], states


@settings(max_examples=200)
@given(spoiled())
def test_team_terms_are_robot_terms_robot_by_robot(team_):
    models, states = team_
    robots, terms = team_terms(models, states)
    for i, (m, x) in enumerate(zip(models, states)):
        ref = robot_terms(m, x)
        assert all(bits(a) == bits(b) for a, b in zip(robots[i], ref))
        assert bits(terms.points[i]) == bits(ref[1]) and bits(terms.input_maps[i].ravel()) == bits(ref[2])
        assert bits(terms.drift[i]) == bits(ref[3]) and bits(terms.xs[i]) == bits(ref[0])


@settings(max_examples=200)
@given(spoiled(), st.data(), st.sampled_from([0.033, 0.05]))
def test_moved_points_are_the_float_step_robot_by_robot(team_, data, dt):
    models, states = team_
    us = [(data.draw(speed), data.draw(speed)) for _ in models]
    got = moved_points(models, [x.tolist() for x in states], us, dt)
    for i, (m, x) in enumerate(zip(models, states)):
        try:
            ref = m.point(m.moved(x.tolist(), us[i], dt))
        except ValueError:  # math.cos(inf)
            ref = (math.nan, math.nan)
        assert bits(got[i]) == bits(ref)


@settings(max_examples=200)
@given(team, st.data())
def test_inputs_are_input_from_output_velocity_robot_by_robot(robots, data):
    models, states = [m for m, _ in robots], [x for _, x in robots]
    w = np.array([[data.draw(speed), data.draw(speed)] for _ in robots], dtype=float).reshape(len(robots), 2)
    got = inputs_from_output_velocities(models, states, w)
    for i, (m, x) in enumerate(robots):
        assert bits(got[i]) == bits(m.input_from_output_velocity(x, w[i]))


@settings(max_examples=150)
@given(spoiled())
def test_check_states_names_the_first_robot_not_finite(team_):
    models, states = team_
    ids = [f"r{i}" for i in range(len(models))]
    bad = [i for i, x in enumerate(states) if not np.isfinite(x).all()]
    if not bad:
        check_states(ids, models, states)
        return
    with pytest.raises(ValueError, match=rf"states\['r{bad[0]}'\]"):
        check_states(ids, models, states)


def test_check_states_refuses_a_wrong_length_or_shape_by_name():
    models = [Unicycle(), SingleIntegrator(), Unicycle()]
    for at, x in ((1, np.zeros(3)), (0, np.zeros((1, 3))), (2, np.zeros(2))):
        states = [np.zeros(3), np.zeros(2), np.zeros(3)]
        states[at] = x
        with pytest.raises(ValueError, match=rf"states\['r{at}'\]"):
            check_states(["r0", "r1", "r2"], models, states)
