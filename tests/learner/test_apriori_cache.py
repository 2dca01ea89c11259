"""The a-priori model cache (mrta.learner.apriori.save_bundle) under concurrent writers.

Several processes (a launch's learner and a test run beside it, or two engineers' runs sharing
~/.cache/mrta) may train the same model and save it to the same path at once: each must write
its own temporary file, so every save succeeds and the entry left is a whole bundle.
"""

import multiprocessing as mp

import numpy as np

from mrta.learner.apriori import load_bundle, save_bundle
from mrta.learner.gp import DisturbanceGP

WRITERS, SAVES = 4, 15


def _model(seed: int) -> DisturbanceGP:
    rng = np.random.default_rng(seed)
    X = rng.uniform(-1.0, 1.0, (30, 3))
    return DisturbanceGP().fit(X, 0.01 * np.sin(X), optimize=False)  # the hyperparameters do not matter here


def _save_many(args) -> int:
    path, seed = args
    models = {"r1": _model(seed), "r2": _model(seed + 100)}
    for _ in range(SAVES):
        save_bundle(models, path)
    return seed


def test_concurrent_saves_of_one_entry_all_succeed_and_leave_a_whole_bundle(tmp_path):
    path = tmp_path / "cache" / "team.npz"
    with mp.get_context("fork").Pool(WRITERS) as pool:
        assert sorted(pool.map(_save_many, [(path, s) for s in range(WRITERS)])) == list(range(WRITERS))
    models = load_bundle(path)
    assert sorted(models) == ["r1", "r2"]
    x = np.array([0.1, -0.2, 0.3])
    candidates = [_model(s).psi(x) for s in range(WRITERS)]
    assert any(np.array_equal(models["r1"].psi(x), c) for c in candidates)  # one writer's whole entry
    assert not list(path.parent.glob("*.tmp")), "a temporary file was left behind"
