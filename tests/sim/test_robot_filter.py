"""The agents' robot filter (mrta.sim.robot_filter: plain floats, closed-form QP) against its PIQP reference (mrta.sim.safety).

Seeded random cases: a robot anywhere in the arena (often near a wall), up to five others
around it (often inside the safety radius), each with a measured velocity, and a nominal
input inside or far outside the box. The two must agree on whether to correct, on the
status, and on the input to 1e-9.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mrta.sim import robot_filter, robot_reference
from mrta.sim.robots import SingleIntegrator, Unicycle

UNI, SI = Unicycle(), SingleIntegrator()
TOL = 1e-9


def _case(rng):
    def robot(centre=None, spread=0.3):
        m = UNI if rng.random() < 0.5 else SI
        p = rng.uniform([-1.55, -0.95], [1.55, 0.95]) if centre is None else centre + rng.normal(0, spread, 2)
        x = m.state_from_output(p, rng.uniform(-np.pi, np.pi))
        return m, x

    m, x = robot()
    p = m.output(x)
    others = []
    for _ in range(rng.integers(0, 6)):
        mj, xj = robot(p, spread=rng.choice([0.1, 0.3, 0.8]))
        others.append((mj, xj, rng.normal(0, 0.1, 2), rng.normal(0, 0.1, 2)))  # measured point and centre velocities
    scale = rng.choice([0.5, 1.0, 3.0])
    u = rng.uniform(-1, 1, 2) * m.u_max * scale
    return m, x, u, others


@pytest.mark.parametrize("boundary_disturbance", [0.0, {"unicycle": 0.2}])
def test_the_closed_form_matches_piqp_on_random_cases(boundary_disturbance):
    # the reference solved tighter than its default eps: 1e-9 in w leaves up to ~4e-9 in omega = w / l_p
    ref = robot_reference.create_robot_filter(boundary_disturbance=boundary_disturbance, eps=1e-12)
    fast = robot_filter.create_robot_filter(boundary_disturbance=boundary_disturbance)
    rng = np.random.default_rng(12)
    corrected = 0
    for case in range(500):
        m, x, u, others = _case(rng)
        u_ref, i_ref = ref(m, x, u, others)
        u_fast, i_fast = fast(m, x, tuple(u), [(mj, tuple(xj), tuple(v), tuple(vc)) for mj, xj, v, vc in others])
        assert (i_fast["corrected"], i_fast["status"], i_fast["n_pairs"]) == (
            i_ref["corrected"],
            i_ref["status"],
            i_ref["n_pairs"],
        ), (case, i_fast, i_ref)
        np.testing.assert_allclose(u_fast, u_ref, rtol=0, atol=TOL, err_msg=f"case {case}")
        corrected += i_ref["corrected"]
    assert 100 < corrected < 470  # both kinds of case are well represented


def test_a_safe_command_comes_back_as_the_same_object():
    fast = robot_filter.create_robot_filter()
    u = (0.05, -0.3)
    got, info = fast(UNI, (0.0, 0.0, 0.4), u, [(SI, (0.6, 0.1), (0.0, 0.0), (0.0, 0.0))])
    assert got is u and not info["corrected"]


def test_solve_qp2_is_the_exact_minimiser_and_says_when_nothing_is_feasible():
    # min ||w - (1, 1)||^2 s.t. w0 <= 0, w1 <= 0.5: the vertex (0, 0.5)
    assert robot_filter.solve_qp2((1.0, 1.0), [(1.0, 0.0, 0.0), (0.0, 1.0, 0.5)]) == (0.0, 0.5)
    # one row active: the projection onto w0 + w1 <= 0 (unit normal)
    s = 2**-0.5
    w = robot_filter.solve_qp2((1.0, 1.0), [(s, s, 0.0), (-1.0, 0.0, 5.0)])
    assert w == pytest.approx((0.0, 0.0), abs=1e-15)
    # w0 <= -1 and w0 >= 1: empty
    assert robot_filter.solve_qp2((0.0, 0.0), [(1.0, 0.0, -1.0), (-1.0, 0.0, -1.0)]) is None


_ANY_FLOAT = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([1e200, -1e200, 1e308, -1e308, 1e-300, -5e-324, 0.0, -0.0]),
    st.floats(-2.0, 2.0),
)


@settings(max_examples=400, deadline=None)
@given(
    kind=st.sampled_from([UNI, SI]),
    u=st.tuples(_ANY_FLOAT, _ANY_FLOAT),
    x=st.tuples(_ANY_FLOAT, _ANY_FLOAT, _ANY_FLOAT),
    near=st.lists(
        st.tuples(st.tuples(_ANY_FLOAT, _ANY_FLOAT, _ANY_FLOAT), st.tuples(_ANY_FLOAT, _ANY_FLOAT)), max_size=3
    ),
)
def test_the_robot_filter_is_total_over_every_float(kind, u, x, near):
    """Whatever a command, a state or a neighbour holds (huge, tiny, inf, nan: a buggy or hostile allocator, u =
    (1e200, 0) raised OverflowError here and killed every agent), the filter answers a finite input within the
    robot's limits, and never raises."""
    fast = robot_filter.create_robot_filter()
    others = [(UNI, xj, v) for xj, v in near]
    out, info = fast(kind, x[: kind.n_state], u, others)
    assert all(np.isfinite(out)) and all(abs(v) <= lim for v, lim in zip(out, kind.input_limits))
    assert info["status"] in ("ok", "fallback")


def test_a_huge_command_is_clipped_to_the_box_before_any_arithmetic():
    fast = robot_filter.create_robot_filter()
    out, info = fast(UNI, (0.0, 0.0, 0.0), (1e200, 0.0))
    assert info["clipped"] and out == pytest.approx((UNI.v_max, 0.0))  # nothing near: full speed ahead, no more
    out, info = fast(UNI, (0.0, 0.0, 0.0), (0.1, 0.0))
    assert not info["clipped"] and out == (0.1, 0.0)
