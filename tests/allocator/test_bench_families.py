"""`mrta bench solver --families`: each figure the issue asks for is in the table and the targets."""

from __future__ import annotations

from mrta.bench import families


def test_families_table_reports_medians_p99s_anchors_exactness_and_verdicts(monkeypatch):
    monkeypatch.setattr(families, "SCIP_INSTANCES", 0)  # SCIP takes seconds; its column still prints
    rows = families.run(3, 0, families=("wide",), sizes=[(10, 5)], moving_steps=0, log=lambda s: None)
    (row,) = rows
    assert row["exact"] == row["instances"] == 3
    for key in ("native_ms", "piqp_ms", "native_cpu_ms", "piqp_cpu_ms"):
        med, p99 = row[key]
        assert 0 < med <= p99
    text = families.table(rows)
    assert "gurobi build+solve med/p99 (own m.Runtime) ms" in text and "scip" in text
    verdicts = {target: verdict for verdict, target, _ in families.targets(rows)}
    assert verdicts["exact on every instance"] == "PASS"
    assert verdicts["median <= 1 ms, wide 10x5"] in ("PASS", "MISS")
    gurobi = row["gurobi"]
    if "n" in gurobi:  # a licence: its median and p99 both ways, and the ratio says what it divides by
        assert gurobi["build_solve_ms"] <= gurobi["build_solve_p99_ms"]
        assert gurobi["runtime_ms"] <= gurobi["runtime_p99_ms"]
        (ratio,) = [v for _, t, v in families.targets(rows) if "Gurobi's own runtime" in t]
        assert "Gurobi's m.Runtime median" in ratio
