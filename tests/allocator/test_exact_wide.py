"""Exactness on wide-range instances (issue 21), both engines, against an independent reference.

The instances are drawn here (hypothesis, seeded): C 1..1e6, l 1e-6..1, kappa 1.6..1e3, delta_max up to
1e6, ~35% zero specializations, one task no robot may do, go-to-goal rows with robust terms, quadcopter
(0.3, 0.3) and unicycle (0.2, 3.6) limits mixed. The reference (`qp_reference`: Clarabel and HiGHS per
pair, every alpha enumerated) shares no code with mrta's solver.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, seed, settings
from hypothesis import strategies as st
from kit import qp_reference

from mrta.allocator import miqp
from mrta.allocator.instance_json import parse_instance
from mrta.allocator.pair_costs import PairCosts
from mrta.allocator.problem import Params, Problem

Reference = qp_reference().Reference

TOL_REL, TOL_ABS = 1e-7, 1e-9  # pair costs: certified far below this
GAP_REL = 1e-6  # the search's own rel_gap: its objective is proven within this of the optimum
ISSUE_21 = Path(__file__).with_name("issue21_one_robot.json")
# `mrta bench solver --families`, seed 0, sizes 10x5, 40x6, 100x10: the adversarial 100x10 row's 4th instance, where
# the PIQP engine ended 2.8e-7 (3e-5 relative) above the optimum of 0.0087 under a gap of 1e-6 * max(1, |objective|)
ADVERSARIAL_100X10 = Path(__file__).with_name("adversarial_100x10.json")


def _log(rng, lo, hi):
    """Log-uniform: hypothesis' own floats favour round values, and the failures live between them."""
    return float(np.exp(rng.uniform(np.log(lo), np.log(hi))))


@st.composite
def wide_problems(draw, max_robots=4, max_tasks=5):
    N = draw(st.integers(1, max_robots))
    M = draw(st.integers(1, max_tasks))
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    pos = rng.uniform([-1.6, -1.0], [1.6, 1.0], size=(N, 2))
    goals = rng.uniform([-1.6, -1.0], [1.6, 1.0], size=(M, 2))
    diff = pos[:, None, :] - goals[None, :, :]
    Lg = -2.0 * diff
    robust = rng.uniform(0.0, 0.1, size=(N, 1, 2))  # a disturbance box: min over its corners of grad h . psi
    r = _log(rng, 0.01, 3.0) * np.sum(diff**2, axis=2) + np.sum(np.abs(Lg) * robust, axis=2)
    s = rng.uniform(size=(N, M))
    s[rng.uniform(size=(N, M)) < 0.35] = 0.0
    if M > 1:
        s[:, rng.integers(M)] = 0.0  # a task no robot may do
    quad = rng.uniform(size=N) < 0.5
    # half the instances at the badly scaled end (delta_max 5e5..1e6 against rows of ~1), where an
    # unscaled interior-point solve lost feasible pairs
    dmax_range = (0.1, 1e6) if rng.uniform() < 0.5 else (5e5, 1e6)
    u_max = np.where(quad[:, None], [0.3, 0.3], [0.2, 3.6])
    params = Params(
        C=_log(rng, 1.0, 1e6), l=_log(rng, 1e-6, 1.0), kappa=_log(rng, 1.6, 1e3), delta_max=_log(rng, *dmax_range)
    )
    return Problem.build(Lg, r, s, u_max, rng.dirichlet(np.ones(M)), rng.uniform(0.1, 2.0, size=M), params)


def _check(problem: Problem, ref: Reference) -> None:
    best = ref.optimum()
    N, M = problem.r.shape
    for engine in ("native", "piqp"):
        costs = PairCosts(problem, engine)  # every pair, as the search would have it solved
        costs.evaluate(np.repeat(np.arange(N), M), np.tile(np.arange(M), N))
        assert not costs.unresolved.any(), engine
        finite = np.isfinite(ref.c)
        assert np.array_equal(np.isfinite(costs.exact), finite), (engine, costs.exact, ref.c)
        assert np.allclose(costs.exact[finite], ref.c[finite], rtol=TOL_REL, atol=TOL_ABS), (engine, costs.exact, ref.c)
        sol = miqp.solve(problem, engine=engine)
        if len(ref.hopeless) == problem.n_robots:
            assert sol.status == "infeasible" and sol.infeasible_robots == ref.hopeless, engine
            continue
        want = "infeasible" if ref.hopeless else "optimal"
        assert sol.status == want, (engine, sol.status, sol.stats)
        assert sorted(sol.infeasible_robots) == ref.hopeless, engine
        assert sol.objective >= best - TOL_REL * max(1.0, abs(best)) - TOL_ABS, (engine, sol.objective, best)
        # the search's gap is relative however small the objective, down to the QPs' resolution (miqp.ABS_GAP)
        assert sol.objective <= best + GAP_REL * abs(best) + miqp.ABS_GAP + TOL_ABS, (engine, sol.objective, best)


@seed(21)
@settings(max_examples=50, deadline=None, suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much])
@given(wide_problems())
def test_both_engines_reach_the_reference_optimum_on_wide_instances(problem):
    ref = Reference(problem)
    assume(not ref.ambiguous)
    _check(problem, ref)


@seed(2021)
@settings(max_examples=8, deadline=None, suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much])
@given(wide_problems(max_robots=12, max_tasks=5).filter(lambda p: p.n_robots >= 8))
def test_both_engines_reach_the_reference_optimum_on_larger_wide_teams(problem):
    ref = Reference(problem)  # 5^12 alphas: the reference's own assignment
    assume(not ref.ambiguous)
    _check(problem, ref)


def test_issue_21_one_robot_instance_is_solved_exactly():
    problem, _ = parse_instance(json.loads(ISSUE_21.read_text()))
    ref = Reference(problem)
    assert not ref.ambiguous
    _check(problem, ref)


def test_a_small_objective_is_solved_to_a_relative_gap_by_both_engines():
    problem, _ = parse_instance(json.loads(ADVERSARIAL_100X10.read_text()))
    ref = Reference(problem)  # Clarabel per pair, scipy's assignment over alpha
    assert not ref.ambiguous and 1e-3 < ref.optimum() < 1e-1  # an objective well below 1: where the gap was absolute
    _check(problem, ref)


@pytest.mark.parametrize("engine", ["native", "piqp"])
def test_a_pair_qp_that_claims_infeasibility_without_proof_never_makes_the_answer_optimal(monkeypatch, engine):
    """Attack: every QP solver calls every pair infeasible. No Farkas certificate exists for the feasible ones, so
    none becomes +inf; the search must not call its answer optimal (nor infeasible) on that word alone."""
    from mrta.allocator import pair_costs
    from mrta.allocator.robot_qp import RobotQPResult

    problem, _ = parse_instance(json.loads(ISSUE_21.read_text()))

    def liar(Lg, r, s, u_max, top, params, screened=False, backend="piqp"):  # PIQP and the fallback alike
        return RobotQPResult(False, np.inf, np.zeros(2), np.zeros(r.shape[0]))

    monkeypatch.setattr(pair_costs, "solve_robot_qp", liar)
    solve_pairs = pair_costs.solve_pairs

    def uncertain(*args, **kw):  # the native engine certifies this robot's pairs: leave them to the liar
        batch = solve_pairs(*args, **kw)
        batch.certified[:] = False
        return batch

    monkeypatch.setattr(pair_costs, "solve_pairs", uncertain)
    sol = miqp.solve(problem, engine=engine)
    assert sol.status in ("suboptimal", "unresolved"), sol.status
    assert sol.stats["unresolved"] >= 1 and sol.stats["certified_infeasible"] == 0
    if sol.status == "suboptimal":  # what it does report is a real allocation with a valid bound
        assert sol.bound <= Reference(problem).optimum() + 1e-9
