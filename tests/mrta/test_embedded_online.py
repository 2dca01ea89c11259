"""`mrta run --online` embedded: deterministic online learning (the full exp1 claims: tests/system/test_online.py)."""

from dataclasses import replace

import numpy as np

from mrta.config import load_scenario
from mrta.run.embedded import run_embedded

STEPS = 300  # 10 s of exp1: the first refits of every robot (the first at ~step 25, used from step 28)


def _short(**learner):
    sc = load_scenario("exp1")
    return replace(sc, duration=STEPS * sc.dt, learner=replace(sc.learner, **learner))


def _same(a: dict, b: dict) -> bool:
    return all(np.array_equal(a[c], b[c]) for c in a if not c.startswith("_"))


def test_two_online_runs_are_identical_and_learn_from_no_data():
    runs = [run_embedded(_short(), "robust", 0, online=True) for _ in range(2)]
    a, b = (r.trace.arrays() for r in runs)
    assert _same(a, b)
    learned = runs[0].learner
    assert learned == runs[1].learner and learned["late"] == 0 and learned["fit_errors"] == 0
    assert all(m["version"] >= 2 for m in learned["models"].values()), learned
    # not the a-priori run: the models started from nothing, so the first steps are the nominal rows
    apriori = run_embedded(_short(), "robust", 0).trace.arrays()
    assert not _same(a, apriori)


def test_the_refit_delay_and_the_share_are_the_scenarios():
    later = run_embedded(_short(refit_delay=20), "robust", 0, online=True)
    assert later.learner["refit_delay"] == 20
    assert not _same(later.trace.arrays(), run_embedded(_short(), "robust", 0, online=True).trace.arrays())
    kind = run_embedded(_short(share="kind"), "robust", 0, online=True).learner
    assert kind["share"] == "kind" and list(kind["models"]) == ["unicycle"]
