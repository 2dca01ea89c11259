"""The benchmark anchors (Gurobi, SCIP) against enumeration, and the benchmark end to end."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from mrta.allocator.enumerate import solve_by_enumeration
from mrta.allocator.problem import Params
from mrta.allocator.random_instances import random_problem, random_team, team_problem
from mrta.bench import anchors
from mrta.bench import needs as needs_bench
from mrta.bench import solver as bench

TINY = [(2, 2, 0), (2, 3, 1), (3, 2, 2), (3, 3, 3), (3, 3, 4)]  # (N, M, seed)
# A well-scaled big-M (delta_max 30, top-task slack cap 3 > every r here): at
# the benchmark's delta_max = 1e3 an alpha within the anchors' integrality
# tolerance of 1 buys slack the exact problem lacks (see mrta.bench.anchors).
WELL_SCALED = Params(C=1e3, l=1e-3, kappa=10.0, delta_max=30.0)
# SCIP meets its epigraph rows to feastol 1e-6 absolute: its objective may be
# up to (N + M) * 1e-6 low, which is > 1e-4 relative on the tiniest optima.
SCIP_ABS = 1e-6


def _tiny(N, M, seed, params=None):
    states, goals, s = random_team(np.random.default_rng(1000 + seed), N, M)
    return team_problem(states, goals, s) if params is None else team_problem(states, goals, s, params=params)


def _check_anchor(solve, abs_per_row=0.0):
    for N, M, seed in TINY:
        problem = _tiny(N, M, seed, WELL_SCALED)
        truth = solve_by_enumeration(problem)
        res = solve(problem, time_limit=30)
        assert res.status == "optimal", (N, M, seed, res.status)
        assert res.top is not None and res.top.shape == (N,)
        assert np.isfinite(res.solve_time_s) and np.isfinite(res.build_time_s)
        assert res.objective == pytest.approx(truth.objective, rel=1e-4, abs=abs_per_row * (N + M)), (N, M, seed)
    for N, M, seed in TINY:
        # benchmark parameters: the ROUNDED allocation, evaluated exactly, is the optimum
        problem = _tiny(N, M, seed)
        truth = solve_by_enumeration(problem)
        res = solve(problem, time_limit=30)
        assert res.status == "optimal", (N, M, seed, res.status)
        assert bench.ExactEvaluator(problem)(res.top) == pytest.approx(truth.objective, rel=1e-6), (N, M, seed)


def test_gurobi_matches_enumeration():
    pytest.importorskip("gurobipy")
    if not anchors.gurobi_available():
        pytest.skip("gurobipy installed but no usable licence")
    _check_anchor(anchors.solve_gurobi)


def test_scip_matches_enumeration():
    pytest.importorskip("pyscipopt")
    _check_anchor(anchors.solve_scip, abs_per_row=SCIP_ABS)


def test_gurobi_size_limit_is_a_status_not_a_crash():
    pytest.importorskip("gurobipy")
    if not anchors.gurobi_available():
        pytest.skip("gurobipy installed but no usable licence")
    res = anchors.solve_gurobi(random_problem(np.random.default_rng(0), 20, 5), time_limit=5)
    # the bundled pip licence refuses > 200 variables with quadratic terms; a full licence solves it
    assert res.status in ("size_limit", "optimal", "time_limit")
    if res.status == "size_limit":
        assert res.top is None and np.isnan(res.objective)


def test_available_reports_both():
    av = anchors.available()
    assert set(av) == {"gurobi", "scip"} and all(isinstance(v, bool) for v in av.values())


def test_run_benchmark_tiny_end_to_end(tmp_path, capsys):
    result = bench.run_benchmark(
        sizes=[(2, 2), (3, 3)],
        n_instances=2,
        seed=1,
        sequence_steps=6,
        sequence_teams=[(3, 2)],
        time_limit=10.0,
        scip_cap=1,
        scip_budget_s=10.0,
        anchor_every=3,
        scip_every=5,
        log=lambda s: None,
    )
    assert result["our_bugs"] == []
    labels = [sm["size"] for sm in result["summaries"]]
    assert labels == ["2x2", "3x3", "seq 3x2"]
    for sm in result["summaries"]:
        assert sm["ours"]["n"] == sm["instances"]
        assert sm["enum_errors"] == 0
        for name in ("gurobi", "scip"):
            if result["use"][name]:
                assert sm[name]["tried"] >= 1
    text = bench.report(result)
    assert "targets" in text and "size" in text


def test_missing_anchors_are_skipped_with_a_note(monkeypatch):
    monkeypatch.setattr(anchors, "available", lambda: {"gurobi": False, "scip": False})
    lines = []
    result = bench.run_benchmark(
        sizes=[(2, 2)], n_instances=2, seed=0, sequence_steps=3, sequence_teams=[(2, 2)], log=lines.append
    )
    assert result["our_bugs"] == [] and result["use"] == {"gurobi": False, "scip": False}
    assert any("gurobi not installed" in x for x in lines) and any("scip not installed" in x for x in lines)
    assert "not inst." in bench.report(result)


def test_main_quick_config_returns_zero(tmp_path, monkeypatch, capsys):
    # main() on a tiny configuration: the CLI path (printing, JSON) end to end
    real = bench.run_benchmark

    def tiny(**kw):
        kw.update(
            sizes=[(2, 2)],
            sequence_steps=4,
            sequence_teams=[(2, 2)],
            time_limit=10.0,
            scip_cap=1,
            scip_budget_s=10.0,
            anchor_every=2,
            scip_every=4,
        )
        return real(**kw)

    monkeypatch.setattr(bench, "run_benchmark", tiny)
    monkeypatch.setattr(needs_bench, "main", lambda args: 0)  # its own test: tests/mrta/test_bench_needs.py
    out = tmp_path / "bench.json"
    rc = bench.main(SimpleNamespace(quick=True, instances=2, seed=0, json=str(out)))
    assert rc == 0
    import json

    data = json.loads(out.read_text())
    assert data["our_bugs"] == [] and data["summaries"][0]["size"] == "2x2"
    assert "targets (printed, not enforced)" in capsys.readouterr().out


def test_a_wrong_answer_of_ours_is_reported_loudly(monkeypatch, tmp_path, capsys):
    real_solve = bench.miqp.solve

    def off(problem, seed_top=None, **kw):
        sol = real_solve(problem, seed_top=seed_top, **kw)
        sol.objective += 1e-3  # claims a worse optimum than it has
        return sol

    monkeypatch.setattr(bench.miqp, "solve", off)
    real = bench.run_benchmark

    def tiny(**kw):
        kw.update(sizes=[(2, 2)], sequence_steps=0, use_anchors=())
        return real(**kw)

    monkeypatch.setattr(bench, "run_benchmark", tiny)
    monkeypatch.setattr(needs_bench, "main", lambda args: 0)  # the sizes' check alone makes the exit status 1
    rc = bench.main(SimpleNamespace(quick=True, instances=1, seed=0, json=None))
    assert rc == 1
    assert "OUR BUG" in capsys.readouterr().out


def test_engines_disagreeing_is_reported_loudly(monkeypatch, capsys):
    real_solve = bench.miqp.solve

    def skewed(problem, seed_top=None, **kw):
        sol = real_solve(problem, seed_top=seed_top, **kw)
        if kw.get("engine") == "piqp":
            sol.objective += 1e-6  # the PIQP engine alone claims another optimum
        return sol

    monkeypatch.setattr(bench.miqp, "solve", skewed)
    result = bench.run_benchmark(
        sizes=[(2, 2)], n_instances=1, seed=0, sequence_steps=0, use_anchors=(), log=lambda s: None
    )
    assert any("engines disagree" in b["message"] for b in result["our_bugs"])


def test_report_prints_the_issue_targets_and_the_engine_line():
    result = bench.run_benchmark(
        sizes=[(10, 5)], n_instances=2, seed=0, sequence_steps=0, use_anchors=(), log=lambda s: None
    )
    text = bench.report(result)
    assert "median <= 1 ms at 10x5" in text and "median <= 20 ms at 100x10: not measured" in text
    assert ">= 30x faster than gurobi" in text
    line = next(x for x in text.splitlines() if "engines: PIQP-engine vs native-engine" in x)
    assert "10x5" in line and " vs " in line
    assert result["summaries"][0]["piqp_engine"]["n"] == 2


@pytest.mark.parametrize("name", ["gurobi", "scip"])
def test_anchors_model_the_needs(name):
    """Head counts, requirements and idling as the anchors' rows: their optimum is enumeration's."""
    from mrta.allocator.problem import Needs, Problem

    pytest.importorskip("gurobipy" if name == "gurobi" else "pyscipopt")
    if name == "gurobi" and not anchors.gurobi_available():
        pytest.skip("gurobipy installed but no usable licence")
    solve = anchors.solve_gurobi if name == "gurobi" else anchors.solve_scip
    cases = [
        Needs.build(3, 2, n_max=[1, 1], allow_idle=True),
        Needs.build(3, 2, n_min=[2, 0], capability=[[1.0], [0.0], [1.0]], requires=[[0.0], [1.0]]),
        Needs.build(3, 3, n_min=[1, 1, 0], n_max=[1, 1, 0], allow_idle=True),
    ]
    for seed, needs in enumerate(cases):
        p = _tiny(3, needs.requires.shape[0], seed, WELL_SCALED)
        problem = Problem.build(p.Lg, p.r, p.s, p.u_max, p.pi_star, p.T, p.params, needs=needs)
        truth = solve_by_enumeration(problem)
        res = solve(problem, time_limit=30)
        assert res.status == "optimal" and truth.status == "optimal", (seed, res.status)
        assert res.objective == pytest.approx(truth.objective, rel=1e-4, abs=SCIP_ABS * 6), seed
        assert np.array_equal(np.bincount(res.top[res.top >= 0], minlength=3)[:2] >= needs.n_min[:2], [True, True])
