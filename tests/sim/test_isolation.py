"""The team filter isolates a robot it cannot use (mrta.sim.isolation), from the attacker's side.

r3, with its own valid identity, announced l_p = 1e-13: the team filter failed ("singular output map") and gave
every robot zero, so r1, r2 and r4 stood still for as long as r3 kept announcing it. Now whatever one robot's
model, state or nominal input holds, the others are commanded as if it were a static obstacle where it stands
(or, with no position, not there at all): a robot far from it gets exactly the answer it gets without it, and a
near one a command its own filter, told the bad robot is at rest there, leaves as it is.
"""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from mrta.sim.isolation import Parked
from mrta.sim.robot_filter import create_robot_filter
from mrta.sim.robots import SingleIntegrator, Unicycle
from mrta.sim.safety import create_safety_filter

FILTER = create_safety_filter()
UNI, SI = Unicycle(), SingleIntegrator()
# The robot's own filter with the team's rows and no slack on a pair: a command it leaves unchanged keeps clear
# of every robot passed to it, here the bad one at rest.
STRICT = create_robot_filter(pair_tolerance=1e-6, wall_tolerance=1e-6)

BAD_MODELS = [
    Unicycle(l_p=1e-13),  # the reported attack: a singular output map
    Unicycle(l_p=0.0),
    Unicycle(l_p=float("nan")),
    Unicycle(v_max=0.0),
    Unicycle(v_max=-1.0),
    Unicycle(omega_max=float("inf")),
    SingleIntegrator(speed_max=float("nan")),
]
BAD_STATES = [(float("nan"), 0.0, 0.0), (0.0, float("inf"), 0.0), (1e300, 0.0, 0.0), (0.0, 0.0, 1e200)]


def _team(rng, n, x_max=0.6):
    """n robots in the arena's middle (x up to x_max), close enough that pairs bind, each driven anywhere."""
    models, states, u = [], [], []
    for _ in range(n):
        m = UNI if rng.random() < 0.6 else SI
        p = rng.uniform([-0.6 - (0.6 - x_max), -0.4], [x_max, 0.4])
        x = m.state_from_output(p, rng.uniform(-np.pi, np.pi))
        models.append(m), states.append(x), u.append(rng.uniform(-1, 1, 2) * m.u_max)
    return models, states, np.array(u)


def test_r3_announcing_a_look_ahead_of_1e_13_freezes_nobody_else():
    """exp1's four unicycles side by side, r3 with l_p = 1e-13: before, all four got zero."""
    models = [UNI, UNI, Unicycle(l_p=1e-13), UNI]
    states = [np.array([x, 0.0, 0.0]) for x in (-1.2, 0.05, 0.4, 1.2)]  # r2 driving at r3: the QP must run
    u = np.array([[0.1, 0.0], [0.2, 0.0], [0.1, 0.0], [-0.1, 0.0]])
    out, info = FILTER(models, states, u)
    assert info["isolated"] == {2: "singular output map"}
    assert np.all(out[2] == 0.0)
    for i in (0, 1, 3):  # each moves, and keeps clear of r3 standing where it is
        assert np.any(out[i] != 0.0)
        others = [(Parked("unicycle"), tuple(states[2][:2]), (0.0, 0.0), (0.0, 0.0))]
        kept, sinfo = STRICT(models[i], tuple(states[i]), tuple(out[i]), others)
        assert not sinfo["corrected"], (i, out[i], kept)


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(2, 7), bad=st.integers(0, 6), how=st.integers(0, 2))
def test_one_bad_robot_never_changes_what_the_others_beyond_its_reach_are_commanded(seed, n, bad, how):
    """A bad model, state or nominal input on a robot beyond the pair radius of all the others: they get what
    the filter gives the team without it, to rounding (before, every one of them got zero)."""
    rng = np.random.default_rng(seed)
    models, states, u = _team(rng, n, x_max=-0.3)  # the others' output points within x <= -0.3
    corner = np.array([1.45, 0.85])  # over 1.75 m from every one of them
    if how == 0:
        models[0] = BAD_MODELS[bad]
        states[0] = np.nan_to_num(UNI.state_from_output(corner, 0.0))[: models[0].n_state]
    elif how == 1:
        models[0], states[0] = UNI, np.array(BAD_STATES[bad % len(BAD_STATES)])
    else:
        u[0], states[0] = (np.nan, np.inf), models[0].state_from_output(corner, 0.0)
    out, info = FILTER(models, states, u)
    assert np.all(np.isfinite(out)) and np.all(np.abs(out) <= np.array([m.u_max for m in _sound(models)]) + 1e-12)
    if how < 2:
        assert np.all(out[0] == 0.0) and 0 in info["isolated"]
    ref, _ = FILTER(models[1:], states[1:], u[1:])
    # to rounding: the team's rows are summed in another order with one robot more (the body rows' 1 ulp)
    np.testing.assert_allclose(out[1:], ref, rtol=1e-12, atol=1e-15)


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(2, 6), bad=st.integers(0, 1))
def test_near_robots_keep_clear_of_a_bad_robot_where_it_stands(seed, n, bad):
    """With a singular (or zero-limit) robot among them, every other robot's command is one its own filter,
    told the bad robot stands still where it is, leaves as it is: the others keep clear of it."""
    rng = np.random.default_rng(seed)
    models, states, u = _team(rng, n)
    models[0] = [Unicycle(l_p=1e-13), Unicycle(v_max=0.0)][bad]
    states[0] = UNI.state_from_output(rng.uniform([-0.6, -0.4], [0.6, 0.4]), rng.uniform(-np.pi, np.pi))
    out, info = FILTER(models, states, u)
    assert 0 in info["isolated"] and np.all(out[0] == 0.0)
    if info["status"] != "ok":  # the others' own QP failed (a crowd): they stopped, which is safe
        return
    p_bad = models[0].point(tuple(states[0]))
    for i in range(1, n):
        others = [(Parked(models[0].kind), p_bad, (0.0, 0.0), (0.0, 0.0))]
        others += [
            (models[j], tuple(states[j]), _w(models[j], states[j], out[j]), _c(models[j], states[j], out[j]))
            for j in range(1, n)
            if j != i
        ]
        _, sinfo = create_robot_filter(pair_tolerance=0.1)(models[i], tuple(states[i]), tuple(out[i]), others)
        assert not sinfo["corrected"], i


def _w(m, x, u):
    J, _ = m.point_map(tuple(x))
    return (J[0] * u[0] + J[1] * u[1], J[2] * u[0] + J[3] * u[1])


def _c(m, x, u):
    """The body centre's velocity of robot m at state x under input u (c' = K u)."""
    K, _ = m.centre_map(tuple(x))
    return (K[0] * u[0] + K[1] * u[1], K[2] * u[0] + K[3] * u[1])


def _sound(models):
    return [m if all(math.isfinite(v) and v > 0 for v in m.input_limits) else SI for m in models]
