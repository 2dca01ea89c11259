"""The decomposed safety filter (one QP per independent cluster, redundant rows dropped) against the whole-team QP."""
import numpy as np
import pytest

from sim.robots import SingleIntegrator, Unicycle
from sim.safety import clusters, create_safety_filter
from sim.world import Arena

UNI, SI = Unicycle(), SingleIntegrator()
# Solved tightly, so that the two paths differ by the solver's tolerance only (the
# default eps = 1e-9 leaves the whole-team answer up to ~1e-8 off where its polish
# cannot find the active set; the clusters' smaller QPs are polished more often).
WHOLE = create_safety_filter(decompose=False, eps=1e-11)
SPLIT = create_safety_filter(decompose=True, eps=1e-11)


def random_team(rng, n, spread, min_gap=0.2):
    """n robots of both kinds, output points at least min_gap apart in a box around a random centre
    (crowded when `spread` is small), nominal inputs towards the box's centre, some beyond the limits."""
    arena = Arena()
    cx, cy = rng.uniform(-0.8, 0.8), rng.uniform(-0.4, 0.4)
    points = []
    while len(points) < n:
        q = np.clip([cx + rng.uniform(-spread, spread) * 1.6, cy + rng.uniform(-spread, spread)],
                    [arena.x_min + 0.15, arena.y_min + 0.15], [arena.x_max - 0.15, arena.y_max - 0.15])
        if all(np.hypot(*(q - o)) >= min_gap for o in points):
            points.append(q)
        else:
            spread *= 1.01  # room for the rest
    models, states, u = [], [], np.zeros((n, 2))
    for i, q in enumerate(points):
        m = UNI if rng.random() < 0.5 else SI
        models.append(m)
        if m is UNI:
            th = rng.uniform(-np.pi, np.pi)
            states.append(np.array([q[0] - m.l_p * np.cos(th), q[1] - m.l_p * np.sin(th), th]))
        else:
            states.append(np.array(q))
        towards = np.array([cx, cy]) - q
        u[i] = np.linalg.solve(m.output_jacobian(states[-1]) @ m.g(states[-1]), towards) * rng.uniform(0.5, 3.0)
        u[i] += rng.normal(0.0, 0.3, 2) * m.u_max
    return models, states, u


@pytest.mark.parametrize("seed", range(40))
def test_decomposed_filter_returns_the_whole_team_inputs(seed):
    rng = np.random.default_rng(seed)
    n = int(rng.integers(2, 40))
    models, states, u = random_team(rng, n, spread=rng.choice([0.15, 0.4, 1.0]))
    u_whole, info_whole = WHOLE(models, states, u)
    u_split, info_split = SPLIT(models, states, u)
    assert info_split["status"] == info_whole["status"] == "ok" and info_whole["qp"]
    np.testing.assert_allclose(u_split, u_whole, rtol=0, atol=1e-9)


def test_far_apart_groups_are_separate_qps():
    """Two crowded groups at opposite ends of the arena: no QP spans both, and the answer is the whole team's."""
    rng = np.random.default_rng(7)
    states = [np.array([-1.2 + 0.2 * k, 0.0]) for k in range(3)] + [np.array([0.9 + 0.2 * k, 0.0]) for k in range(3)]
    models = [SI] * 6
    u = np.tile([[0.2, 0.0], [-0.2, 0.0], [0.2, 0.0]], (2, 1)) + rng.normal(0, 0.01, (6, 2))
    u_split, info = SPLIT(models, states, u)
    assert info["status"] == "ok" and info["qp"] and info["n_qps"] >= 2 and info["largest_qp"] <= 3
    np.testing.assert_allclose(u_split, WHOLE(models, states, u)[0], rtol=0, atol=1e-9)


def test_clusters_follow_chains_of_rows():
    """Rows linking 0-1 and 1-3 make {0, 1, 3} one cluster; 2 and 4 stand alone."""
    G = np.zeros((3, 10))
    G[0, [0, 2]] = 1.0   # robots 0, 1
    G[1, [3, 7]] = 1.0   # robots 1, 3
    G[2, [4]] = 1.0      # robot 2 alone
    assert [c.tolist() for c in clusters(G, 5)] == [[0, 1, 3], [2], [4]]


@pytest.mark.parametrize("seed", range(8))
def test_a_large_cluster_solved_sparse_gives_the_whole_team_inputs(seed, monkeypatch):
    """A crowded team of 30-60 robots is one cluster of >= SPARSE_FROM variables: PIQP's sparse solver."""
    import sim.safety_qp as safety

    used = []
    real = safety._solve
    monkeypatch.setattr(safety, "_solve", lambda *a: used.append(a[-1]) or real(*a))
    rng = np.random.default_rng(100 + seed)
    models, states, u = random_team(rng, int(rng.integers(30, 60)), spread=0.3)
    u_whole, info_whole = WHOLE(models, states, u)
    used.clear()
    u_split, info_split = SPLIT(models, states, u)
    assert info_split["status"] == info_whole["status"] == "ok"
    assert True in used  # the sparse path ran
    np.testing.assert_allclose(u_split, u_whole, rtol=0, atol=1e-9)
