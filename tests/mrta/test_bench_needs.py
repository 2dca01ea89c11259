"""`mrta bench needs`, and its part of `mrta bench solver`: an answer off enumeration is exit status 1."""

from __future__ import annotations

from types import SimpleNamespace

from mrta.bench import needs, solver


def test_the_needs_bench_is_exact_on_a_few_instances_and_exits_0(capsys):
    rc = needs.main(SimpleNamespace(instances=3, seed=5, quick=True, json=None))
    out = capsys.readouterr().out
    assert rc == 0, out
    assert "exact against enumeration (random needs, both engines): 20/20" in out
    assert "exact against enumeration (random needs and charge rows, both engines): 20/20" in out


def test_the_needs_bench_exits_1_when_an_answer_is_off_enumeration(monkeypatch, capsys):
    real = needs.exactness
    monkeypatch.setattr(needs, "exactness", lambda n, seed, charges=False: {**real(n, seed, charges), "agree": 0})
    assert needs.main(SimpleNamespace(instances=3, seed=5, quick=True, json=None)) == 1
    assert "exact against enumeration (random needs, both engines): 0/20" in capsys.readouterr().out


def test_the_solver_bench_runs_the_needs_bench_with_its_seed_and_quickness(monkeypatch):
    seen = []
    monkeypatch.setattr(needs, "main", lambda args: seen.append(args) or 1)
    monkeypatch.setattr(solver, "run_benchmark", lambda **kw: {"machine": {}, "our_bugs": []})
    monkeypatch.setattr(solver, "report", lambda result: "")
    rc = solver.main(SimpleNamespace(quick=True, instances=2, seed=7, json=None))
    assert rc == 1  # the needs bench's failure is the solver bench's
    assert [(a.seed, a.quick, a.json) for a in seen] == [(7, True, None)]
