"""The native pair engine on wide-range pairs and pairs whose optimum rests on the input box, against the
independent reference (`qp_reference`: HiGHS and Clarabel, no code shared with mrta's QPs)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from kit import qp_reference

from mrta.allocator.pair_qp import solve_pairs
from mrta.allocator.problem import Params
from mrta.allocator.random_instances import wide_problem

_reference = qp_reference()
pair_cost, feasibility_margin = _reference.pair_cost, _reference.feasibility_margin
TOL_REL, TOL_ABS = 1e-7, 1e-9  # the reference's own accuracy (Clarabel at 1e-10); certified pairs are far closer


def _check_point(Lg, r, s, u_max, m, params, u, d, cost):
    """The certified point meets every row of the pair's QP and costs what the engine says."""
    assert np.all(Lg @ u + d >= r - 1e-12 * (1 + np.abs(r)))
    assert np.all(np.abs(u) <= u_max) and np.all((d >= 0) & (d <= params.delta_max))
    assert np.all(np.delete(d, m) >= params.kappa * d[m] * (1 - 1e-12))
    assert cost == pytest.approx(u @ u + params.l * s @ (d * d), rel=1e-12, abs=1e-300)


def _pairs_against_reference(problems):
    """(certified, feasible by the reference, on the box at the reference's optimum and certified)."""
    certified = feasible = 0
    for pb in problems:
        p = pb.params
        N, M = pb.n_robots, pb.n_tasks
        rows, cols = np.repeat(np.arange(N), M), np.tile(np.arange(M), N)
        batch = solve_pairs(pb.Lg, pb.r, pb.s, pb.u_max, cols, p, max_iter=20, rows=rows)
        for k, (i, m) in enumerate(zip(rows.tolist(), cols.tolist())):
            ref = pair_cost(pb.Lg[i], pb.r[i], pb.s[i], pb.u_max[i], m, p.l, p.kappa, p.delta_max)
            feasible += bool(np.isfinite(ref))
            if not batch.certified[k]:
                assert batch.lower[k] <= ref + TOL_ABS + TOL_REL * abs(ref)  # the bound stays a bound
                continue
            certified += 1
            assert np.isfinite(ref), (i, m)
            assert abs(batch.cost[k] - ref) <= TOL_ABS + TOL_REL * abs(ref), (batch.cost[k], ref)
            _check_point(pb.Lg[i], pb.r[i], pb.s[i], pb.u_max[i], m, p, batch.u[k], batch.delta[k], batch.cost[k])
    return certified, feasible


def test_wide_family_pairs_are_certified_at_the_reference_cost():
    rng = np.random.default_rng(2101)
    certified, feasible = _pairs_against_reference([wide_problem(rng, 6, int(rng.integers(2, 7))) for _ in range(16)])
    # nearly every feasible pair certified: on the box, on a task row's slack cap (the rest go to PIQP)
    assert certified >= 0.98 * feasible, (certified, feasible)


@given(st.integers(0, 2**32 - 1), st.integers(8, 16))
@settings(max_examples=12, deadline=None)
def test_wide_pairs_with_many_rows_are_certified_at_the_reference_cost(seed, M):
    # many rows: the steps pass CRASH_AT and start afresh from a pattern minimiser (`pair_steps._crash`)
    rng = np.random.default_rng(seed)
    certified, feasible = _pairs_against_reference([wide_problem(rng, 3, M)])
    assert certified >= 0.9 * feasible - 2, (certified, feasible)


@pytest.mark.parametrize("corner", [False, True])
def test_a_pair_whose_input_rests_on_the_box_is_certified_at_the_reference_cost(corner):
    """Rows that ask for more than the box gives: the optimum holds one input (or both: a corner) at its
    bound, which the active-set steps, clipping to the box, never reach by themselves."""
    rng = np.random.default_rng(2102 + corner)
    on_box = certified = feasible = 0
    for _ in range(200):
        M = int(rng.integers(1, 6))
        kappa, dmax, l = rng.choice([1.6, 30.0, 1e3]), rng.choice([1.0, 10.0, 1e3]), rng.choice([1e-3, 1.0])
        params = Params(kappa=float(kappa), delta_max=float(dmax), l=float(l))
        u_max = np.array([0.3, 0.3]) if rng.random() < 0.5 else np.array([0.2, 3.6])
        Lg = rng.normal(size=(M, 2)) * rng.choice([0.1, 1.0, 10.0])
        if corner:  # every row pulls the same diagonal way
            Lg = np.abs(Lg) * rng.choice([-1.0, 1.0], size=2)
        r = rng.uniform(0.5, 2.0, size=M) * (np.abs(Lg) @ u_max)  # up to twice what the box gives
        s = np.where(rng.random(M) < 0.3, 0.0, rng.uniform(size=M))
        m = int(rng.integers(M))
        batch = solve_pairs(Lg[None], r[None], s[None], u_max[None], np.array([m]), params, max_iter=20)
        margin = feasibility_margin(Lg, r, u_max, m, params.kappa, params.delta_max)
        if abs(margin) < _reference.AMBIGUOUS_MARGIN:
            continue  # ill-posed: feasible or not by less than the reference can tell
        ref = pair_cost(Lg, r, s, u_max, m, params.l, params.kappa, params.delta_max)
        feasible += bool(np.isfinite(ref))
        if not batch.certified[0]:
            continue
        certified += 1
        assert abs(batch.cost[0] - ref) <= TOL_ABS + TOL_REL * abs(ref), (batch.cost[0], ref)
        u = batch.u[0]
        _check_point(Lg, r, s, u_max, m, params, u, batch.delta[0], batch.cost[0])
        held = np.abs(u) == u_max
        on_box += bool(held.all() if corner else held.any())
    # a corner is the rarer optimum
    assert certified >= 0.95 * feasible and on_box >= (0.1 if corner else 0.3) * feasible, (certified, on_box, feasible)


@pytest.mark.parametrize("kind", ["line", "vertex"])
def test_a_pair_whose_task_row_slack_rests_on_its_cap_is_certified_at_the_reference_cost(kind):
    """Rows asking more than delta_max at u = 0: the optimum holds a task row's slack at its cap (on that row's
    line g_n . u = r_n - delta_max, inside the box, or where it meets the box or another such line), which
    the steps, knowing no cap on a task row, never reach (`pair_lines`)."""
    rng = np.random.default_rng(2104 + (kind == "vertex"))
    on_cap = certified = feasible = 0
    for _ in range(200):
        M = int(rng.integers(2, 7))
        kappa, l = rng.choice([1.6, 30.0, 1e3]), rng.choice([1e-3, 1.0, 1e3])
        dmax = float(10.0 ** rng.uniform(-1, 0.5))
        params = Params(kappa=float(kappa), delta_max=dmax, l=float(l))
        u_max = np.array([0.3, 0.3]) if rng.random() < 0.5 else np.array([0.2, 3.6])
        Lg = rng.normal(size=(M, 2)) * 10.0 ** rng.uniform(0, 1.5, size=(M, 1))
        reach = np.abs(Lg) @ u_max
        # some rows above their cap at u = 0, within (line) or beyond (vertex) what the box gives back
        over = rng.uniform(0.2, 0.9 if kind == "line" else 1.2, size=M) * reach
        r = np.where(rng.random(M) < 0.6, dmax + over, rng.uniform(-1.0, 1.0, size=M) * dmax)
        s = np.where(rng.random(M) < 0.3, 0.0, rng.uniform(size=M))
        m = int(rng.integers(M))
        r[m] = rng.uniform(-1.0, 1.0) * dmax / kappa
        margin = feasibility_margin(Lg, r, u_max, m, params.kappa, params.delta_max)
        if abs(margin) < _reference.AMBIGUOUS_MARGIN:
            continue
        ref = pair_cost(Lg, r, s, u_max, m, params.l, params.kappa, params.delta_max)
        if not np.isfinite(ref):
            continue
        feasible += 1
        batch = solve_pairs(Lg[None], r[None], s[None], u_max[None], np.array([m]), params, max_iter=20)
        if not batch.certified[0]:
            continue
        certified += 1
        assert abs(batch.cost[0] - ref) <= TOL_ABS + TOL_REL * abs(ref), (batch.cost[0], ref)
        u, d = batch.u[0], batch.delta[0]
        _check_point(Lg, r, s, u_max, m, params, u, d, batch.cost[0])
        on_cap += bool(np.any(np.delete(r - Lg @ u, m) >= dmax * (1 - 1e-9)))
    assert certified >= 0.97 * feasible and on_cap >= 0.3 * feasible, (certified, on_cap, feasible)


def _two_caps_pair(rng, concurrent=False):
    """A pair whose top row asks more than tau and other rows more than delta_max at u = 0, within what the box
    gives back: the optimum often sits where the top row's cap line crosses another row's. concurrent: a third
    row's cap line through that crossing (a degenerate vertex)."""
    M = int(rng.integers(2, 8))
    kappa, l = _log(rng, 1.6, 1e3), _log(rng, 1e-6, 1e2)
    dmax = _log(rng, 1e-2, 1e4)  # rows of ~1e6 beside slacks of ~1 are past what the reference solves
    params = Params(kappa=kappa, delta_max=dmax, l=l)
    u_max = np.array([0.3, 0.3]) if rng.random() < 0.5 else np.array([0.2, 3.6])
    Lg = rng.normal(size=(M, 2)) * 10.0 ** rng.uniform(-1, 1.5, size=(M, 1))
    reach = np.abs(Lg) @ u_max
    r = np.where(rng.random(M) < 0.5, dmax + rng.uniform(0.1, 0.9, size=M) * reach, rng.uniform(-1, 1, M) * dmax)
    m = int(rng.integers(M))
    r[m] = dmax / kappa + rng.uniform(0.1, 0.9) * reach[m]
    s = np.where(rng.random(M) < 0.35, 0.0, rng.uniform(size=M))
    if concurrent and M >= 3:
        n, k = [j for j in range(M) if j != m][:2]
        u = np.linalg.solve(Lg[[m, n]], [r[m] - dmax / kappa, r[n] - dmax])
        r[k] = Lg[k] @ u + dmax
    return Lg, r, s, u_max, m, params


def _log(rng, lo, hi):
    return float(np.exp(rng.uniform(np.log(lo), np.log(hi))))


def _against_reference(Lg, r, s, u_max, m, params):
    """(feasible, certified, at the top cap and another row's) for one pair; the engine's answer checked."""
    margin = feasibility_margin(Lg, r, u_max, m, params.kappa, params.delta_max)
    if abs(margin) < _reference.AMBIGUOUS_MARGIN:
        return False, False, False
    ref = pair_cost(Lg, r, s, u_max, m, params.l, params.kappa, params.delta_max)
    batch = solve_pairs(Lg[None], r[None], s[None], u_max[None], np.array([m]), params, max_iter=20)
    assert batch.lower[0] <= ref + TOL_ABS + TOL_REL * abs(ref)  # the bound stays a bound
    if not batch.certified[0]:
        return bool(np.isfinite(ref)), False, False
    assert np.isfinite(ref)
    assert abs(batch.cost[0] - ref) <= TOL_ABS + TOL_REL * abs(ref), (batch.cost[0], ref)
    u, d = batch.u[0], batch.delta[0]
    _check_point(Lg, r, s, u_max, m, params, u, d, batch.cost[0])
    tau, a = params.delta_max / params.kappa, r - Lg @ u
    on_both = a[m] >= tau * (1 - 1e-9) and np.any(np.delete(a, m) >= params.delta_max * (1 - 1e-9))
    return True, True, bool(on_both)


@given(st.integers(0, 2**32 - 1), st.booleans())
@settings(max_examples=150, deadline=None)
def test_a_pair_on_two_caps_matches_the_reference_whenever_certified(seed, concurrent):
    _against_reference(*_two_caps_pair(np.random.default_rng(seed), concurrent))


def test_pairs_where_the_top_cap_meets_a_row_cap_are_certified():
    """The vertex of the top row's cap line and another row's (`pair_lines.solve_at_top_crossing`): the
    steps and the one-line folds left these to PIQP (most of the wide family's open pairs at 100x10)."""
    rng = np.random.default_rng(2106)
    feasible = certified = on_both = 0
    for k in range(300):
        f, c, b = _against_reference(*_two_caps_pair(rng, concurrent=k % 5 == 0))
        feasible, certified, on_both = feasible + f, certified + c, on_both + b
    # the one-line folds alone: 90% certified, 10% on both caps
    assert certified >= 0.95 * feasible and on_both >= 0.12 * feasible, (certified, on_both, feasible)
