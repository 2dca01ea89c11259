"""A large team's filter QP projected cluster by cluster (mrta.sim.cluster_projection), against PIQP's optimum on
random sparse rows and the whole-team reference (PIQP's dense QP over every row) on teams of 60-200 robots."""

from __future__ import annotations

import numpy as np
import pytest

from mrta.sim.cluster_projection import project_clusters
from mrta.sim.projection import GAVE_UP, INFEASIBLE, SOLVED
from mrta.sim.robots import SingleIntegrator, Unicycle
from mrta.sim.safety import create_safety_filter
from mrta.sim.safety_qp import _polish, _Rows, _solve
from mrta.sim.world import Arena

UNI, SI = Unicycle(), SingleIntegrator()
ARENA = Arena(-5.6, 5.6, -3.5, 3.5)
WHOLE = create_safety_filter(arena=ARENA, decompose=False, eps=1e-11)  # the reference
DEFAULT = create_safety_filter(arena=ARENA, eps=1e-11)


def sparse_rows(rng, n):
    """Rows over n robots in a line: pair rows between near robots only (so there are many clusters), one-robot
    rows, repeated and scaled (dependent) rows, some far from binding."""
    R = int(rng.integers(1, 4 * n + 2))
    a = rng.integers(0, n, R)
    b = np.clip(a + rng.integers(-2, 3, R), 0, n - 1)
    ga, gb = rng.normal(size=(R, 2)), rng.normal(size=(R, 2))
    one = (rng.random(R) < 0.3) | (a == b)
    b[one], gb[one] = a[one], 0.0
    h = rng.normal(size=R) * rng.choice([0.1, 1.0]) + rng.choice([0.0, 0.5])
    dup = rng.integers(0, R, R // 5)
    scale = rng.choice([1.0, 3.0], len(dup))[:, None]
    return _Rows(
        np.concatenate([a, a[dup]]),
        np.concatenate([ga, ga[dup] * scale]),
        np.concatenate([b, b[dup]]),
        np.concatenate([gb, gb[dup] * scale]),
        np.concatenate([h, h[dup] * scale[:, 0]]),
    )


@pytest.mark.parametrize("seed", range(40))
def test_the_clusters_projection_is_piqps_optimum_on_random_sparse_rows(seed):
    """SOLVED: PIQP's (polished) optimum of the whole QP, every row held; INFEASIBLE only where PIQP finds none."""
    rng = np.random.default_rng(900 + seed)
    n = int(rng.integers(1, 25))
    rows = sparse_rows(rng, n)
    w0 = rng.normal(size=(n, 2))
    status, w, active, projected, largest = project_clusters(w0, rows.a, rows.ga, rows.b, rows.gb, rows.h, 1000)
    st, ref = _solve(w0.ravel(), rows.dense(n), rows.h, 1e-11)
    if status == SOLVED:
        assert st.name == "PIQP_SOLVED"
        np.testing.assert_allclose(w, _polish(ref.reshape(n, 2), w0, rows), rtol=0, atol=1e-7)
        assert np.all(rows.lhs(w) <= rows.h + 1e-10)
        assert largest <= n and (projected > 0) == bool(np.any(rows.lhs(w0) > rows.h + 1e-13))
    else:
        assert status == INFEASIBLE and st.name == "PIQP_PRIMAL_INFEASIBLE"


def test_a_row_the_first_answer_violates_joins_and_merges_the_clusters():
    """Three robots in a line: only a-b is violated at the nominal inputs; pushing b back violates b-c, which
    joins in the next round and makes one cluster of the three: the answer is the whole QP's."""
    e = np.array([1.0, 0.0])
    rows = _Rows(np.array([0, 1]), np.array([e, e]), np.array([1, 2]), np.array([-e, -e]), np.array([0.0, 0.0]))
    w0 = np.array([[1.0, 0.0], [0.0, 0.0], [0.0, 0.0]])  # a drives into b; b-c holds at w0 (0 <= 0)
    status, w, active, projected, largest = project_clusters(w0, rows.a, rows.ga, rows.b, rows.gb, rows.h, 10)
    assert status == SOLVED and projected == 2 and largest == 3 and active == 2
    np.testing.assert_allclose(w, [[1 / 3, 0.0], [1 / 3, 0.0], [1 / 3, 0.0]], atol=1e-12)
    assert project_clusters(w0, rows.a, rows.ga, rows.b, rows.gb, rows.h, 2)[0] == GAVE_UP  # 3 robots > 2


def assert_same_answer(u, u_ref, models, states, u_nom):
    """u is the reference's answer in the output points' velocities w = J u (m/s) within 1e-6 (where PIQP's
    reference cannot polish a degenerate active set it is ~1e-7 off; a unicycle's omega is w / 0.05), at no more
    than its cost: the tested answer is the exact one."""
    J = [m.output_jacobian(x) @ m.g(x) for m, x in zip(models, states)]
    w, w_ref, w_nom = ([Ji @ vi for Ji, vi in zip(J, v)] for v in (u, u_ref, u_nom))
    np.testing.assert_allclose(w, w_ref, rtol=0, atol=1e-6)
    cost = lambda v: sum(np.sum((vi - ni) ** 2) for vi, ni in zip(v, w_nom))
    assert cost(w) <= cost(w_ref) * (1 + 1e-12) + 1e-15


def grid_team(rng, columns, rows, gap=0.3):
    """A checkerboard of quadcopters and unicycles (team1000's, smaller) with jittered output points, each driven
    at the nearest of 8 goals at 0.08-0.1 m/s: many pair rows near binding, clusters of a few to tens of robots."""
    models, states, u = [], [], []
    goals = rng.uniform([-2.5, -1.5], [2.5, 1.5], (8, 2))
    for k in range(columns * rows):
        c, r = k % columns, k // columns
        p = np.array([(c - (columns - 1) / 2) * gap, (r - (rows - 1) / 2) * gap]) + rng.uniform(-0.01, 0.01, 2)
        m = UNI if (c + r) % 2 else SI
        x = m.state_from_output(p, rng.uniform(-np.pi, np.pi))
        towards = goals[np.argmin(np.linalg.norm(goals - p, axis=1))] - p  # neighbours mostly alike, as allocated
        models.append(m), states.append(x)  # at 0.08-0.1 m/s, near a unicycle's limit
        speed = rng.uniform(0.08, 0.1) / np.linalg.norm(towards)
        u.append(np.linalg.solve(m.output_jacobian(x) @ m.g(x), towards * speed))
    return models, states, np.array(u)


@pytest.mark.parametrize("seed", range(6))
def test_a_large_team_is_projected_by_clusters_to_the_whole_team_answer(seed):
    """60-200 robots with many rows near binding (not projected whole): the clusters' projections certify the
    answer (no PIQP QP) and it is the reference's."""
    rng = np.random.default_rng(40 + seed)
    models, states, u = grid_team(rng, int(rng.integers(10, 20)), int(rng.integers(6, 10)))
    u_ref, info_ref = WHOLE(models, states, u)
    u_fast, info = DEFAULT(models, states, u)
    assert info["status"] == info_ref["status"] == "ok"
    assert info["n_qps"] == 0 and info["active_rows"] > 0  # certified, by clusters
    assert_same_answer(u_fast, u_ref, models, states, u)


def test_a_cluster_beyond_its_size_goes_to_the_lazy_clusters_and_piqp(monkeypatch):
    """CLUSTER_ROBOTS_UP_TO lowered to 2: a cluster of more robots gives up, and the lazy PIQP clusters answer
    the whole team's inputs."""
    import mrta.sim.safety_qp as safety_qp

    rng = np.random.default_rng(3)
    models, states, u = grid_team(rng, 14, 8)
    monkeypatch.setattr(safety_qp, "CLUSTER_ROBOTS_UP_TO", 2)
    u_fast, info = DEFAULT(models, states, u)
    assert info["status"] == "ok" and info["n_qps"] >= 1 and "active_rows" not in info
    assert_same_answer(u_fast, WHOLE(models, states, u)[0], models, states, u)
