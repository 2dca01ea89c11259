"""agents/clear.py: the test tried before the robot filter builds its rows must never say "clear" for a command the
filter would change, on wide seeded families and on every float; and it must say so in the common case (else it
saves nothing)."""

from __future__ import annotations

import math

from hypothesis import given, settings
from hypothesis import strategies as st

from mrta.agents.clear import clear_test
from mrta.agents.guard import PAIR_RADIUS
from mrta.sim.dynamics import Arena
from mrta.sim.filter_rows import FilterRows
from mrta.sim.kinds import ROBOT_KINDS
from mrta.sim.robot_filter import create_robot_filter

MODELS = {k: cls() for k, cls in ROBOT_KINDS.items()}
KINDS = sorted(MODELS)


def _pair(options):
    """(the filter, a clear-test maker) with the same parameters."""
    rows = FilterRows(pair_radius=PAIR_RADIUS, **options)
    return create_robot_filter(pair_radius=PAIR_RADIUS, **options), lambda m: clear_test(rows, m, MODELS)


_options = st.fixed_dictionaries(
    {
        "arena": st.sampled_from([Arena(), Arena(-0.5, 0.5, -0.4, 0.4), Arena(-20.0, 20.0, -10.0, 10.0)]),
        "safety_radius": st.sampled_from([0.05, 0.17, 0.4]),
        "barrier_gain": st.sampled_from([1e-3, 1.0, 100.0, 1e5]),
        "boundary_disturbance": st.sampled_from([0.0, {"unicycle": 0.2}, {"single_integrator": 0.05}]),
    }
)
_frac = st.floats(-1.2, 1.2)
_vel = st.one_of(st.just((0.0, 0.0)), st.tuples(st.floats(-0.8, 0.8), st.floats(-0.8, 0.8)))


@st.composite
def _case(draw):
    options = draw(_options)
    a = options["arena"]
    kind = draw(st.sampled_from(KINDS))
    m = MODELS[kind]
    # anywhere from the middle to just beyond a wall; the others around it, near or inside the safety radius
    px = draw(_frac) * (a.x_max - a.x_min) / 2
    py = draw(_frac) * (a.y_max - a.y_min) / 2
    x = tuple(m.pose_state(px, py, draw(st.floats(-math.pi, math.pi))))
    others = []
    for _ in range(draw(st.integers(0, 5))):
        mj = MODELS[draw(st.sampled_from(KINDS))]
        # often just outside the safety radius (or a body's), where the margins and the bodies' rows decide
        d = draw(st.one_of(st.floats(0.0, 1.0), st.floats(-0.02, 0.15).map(lambda e: options["safety_radius"] + e)))
        th = draw(st.floats(-math.pi, math.pi))
        xj = tuple(mj.pose_state(px + d * math.cos(th), py + d * math.sin(th), draw(st.floats(-math.pi, math.pi))))
        others.append((mj, xj, draw(_vel), draw(_vel)))
    lim = m.input_limits
    scale = draw(st.sampled_from([0.0, 0.02, 0.2, 1.0, 1.5]))
    u = (draw(_frac) * lim[0] * scale, draw(_frac) * lim[1] * scale)
    return options, m, x, u, others


@settings(max_examples=1500, deadline=None, derandomize=True)
@given(_case())
def test_clear_only_when_the_filter_returns_the_command_itself(case):
    options, m, x, u, others = case
    robot_fn, make = _pair(options)
    if make(m)(x, u, others):
        got, info = robot_fn(m, x, u, others)
        assert got is u and not info["corrected"], info


def test_clear_says_so_for_a_slow_command_among_robots_at_rest():
    # team64's start: output points 0.293 m apart (beyond the safety radius and its margin band), all at rest
    robot_fn, make = _pair({})
    for kind in KINDS:
        m = MODELS[kind]
        x = tuple(m.pose_state(0.0, 0.0, 0.3))
        others = [
            (MODELS[KINDS[k % 2]], tuple(MODELS[KINDS[k % 2]].pose_state(dx, dy, 1.0)), (0.0, 0.0), (0.0, 0.0))
            for k, (dx, dy) in enumerate([(0.293, 0.0), (-0.293, 0.0), (0.0, 0.293), (0.293, 0.293)])
        ]
        u = (0.02, 0.05)
        assert make(m)(x, u, others)
        assert robot_fn(m, x, u, others)[0] is u


def test_not_clear_when_a_row_binds():
    robot_fn, make = _pair({})
    m = MODELS["single_integrator"]
    x = (0.0, 0.0)
    near = [(m, (0.25, 0.0), (0.0, 0.0), (0.0, 0.0))]
    towards = (m.input_limits[0], 0.0)  # full speed at a robot 0.25 m away
    assert not make(m)(x, towards, near)
    assert robot_fn(m, x, towards, near)[1]["corrected"]
    # inside the margin band the margin counts: 0.05 m/s towards a robot 1 cm outside the safety radius is too fast
    inside_band = [(m, (0.18, 0.0), (0.0, 0.0), (0.0, 0.0))]
    assert robot_fn(m, x, (0.05, 0.0), inside_band)[1]["corrected"]
    assert not make(m)(x, (0.05, 0.0), inside_band)
    assert make(m)(x, (-0.05, 0.0), inside_band)  # away from it
    at_wall = (Arena().x_max - 0.07, 0.0)  # its output point at the wall margin, driving into it
    assert not make(m)(at_wall, towards, [])
    assert not make(m)(x, (math.nan, 0.0), [])
    assert not make(m)(x, (2 * m.input_limits[0], 0.0), [])  # outside the box: the filter clips or corrects


_ANY = st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.sampled_from([1e300, -1e300, 1e-300, 0.0]))


@settings(max_examples=300, deadline=None, derandomize=True)
@given(
    st.sampled_from(KINDS),
    st.tuples(_ANY, _ANY, _ANY),
    st.tuples(_ANY, _ANY),
    st.tuples(_ANY, _ANY, _ANY),
    st.tuples(_ANY, _ANY),
)
def test_clear_is_total_and_agrees_with_the_filter_on_every_float(kind, x, u, xj, v):
    robot_fn, make = _pair({})
    m = MODELS[kind]
    x = x[: m.n_state]
    others = [(MODELS["unicycle"], xj, v, v)]
    if make(m)(x, u, others):  # never raises; and clear only where the filter agrees
        got, info = robot_fn(m, x, u, others)
        assert got is u and not info["corrected"]
