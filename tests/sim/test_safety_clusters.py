"""The decomposed safety filter against the whole-team QP (PIQP's dense solver, the reference): the exact dual
active-set projection (the default, mrta.sim.projection) and PIQP's QP per independent cluster (its fallback)."""

import numpy as np
import pytest

from mrta.sim.robots import SingleIntegrator, Unicycle
from mrta.sim.safety import clusters, create_safety_filter
from mrta.sim.world import DT, Arena, World

UNI, SI = Unicycle(), SingleIntegrator()
# Solved tightly, so that the two paths differ by the solver's tolerance only (the
# default eps = 1e-9 leaves the whole-team answer up to ~1e-8 off where its polish
# cannot find the active set; the clusters' smaller QPs are polished more often).
WHOLE = create_safety_filter(decompose=False, eps=1e-11)
SPLIT = create_safety_filter(decompose=True, active_set=False, eps=1e-11)  # PIQP per cluster
ACTIVE = create_safety_filter(eps=1e-11)  # the default: the active-set projection first


def random_team(rng, n, spread, min_gap=0.2, body_gap=0.2):
    """n robots of both kinds, output points at least min_gap apart and body centres body_gap (near the end of the
    body rows' 0.14 m and their 0.08 m band: few such rows bind at the start) in a box around a random centre (crowded when `spread` is small), nominal inputs
    towards the box's centre, some beyond the limits."""
    arena = Arena()
    cx, cy = rng.uniform(-0.8, 0.8), rng.uniform(-0.4, 0.4)
    models, states, points = [], [], []
    while len(points) < n:
        q = np.clip(
            [cx + rng.uniform(-spread, spread) * 1.6, cy + rng.uniform(-spread, spread)],
            [arena.x_min + 0.15, arena.y_min + 0.15],
            [arena.x_max - 0.15, arena.y_max - 0.15],
        )
        m = UNI if rng.random() < 0.5 else SI
        if m is UNI:
            th = rng.uniform(-np.pi, np.pi)
            x = np.array([q[0] - m.l_p * np.cos(th), q[1] - m.l_p * np.sin(th), th])
        else:
            x = np.array(q)
        if all(np.hypot(*(q - o)) >= min_gap for o in points) and all(
            np.hypot(*(x[:2] - o[:2])) >= body_gap for o in states
        ):
            models.append(m), states.append(x), points.append(q)
        else:
            spread *= 1.01  # room for the rest
    u = np.zeros((n, 2))
    for i, (m, q) in enumerate(zip(models, points)):
        towards = np.array([cx, cy]) - q
        u[i] = np.linalg.solve(m.output_jacobian(states[i]) @ m.g(states[i]), towards) * rng.uniform(0.5, 3.0)
        u[i] += rng.normal(0.0, 0.3, 2) * m.u_max
    return models, states, u


def assert_same_answer(u, u_ref, models, states, u_nom, atol=1e-9):
    """u is the reference QP's answer u_ref: within atol, or, where PIQP's reference cannot polish its answer (the
    body rows, nearly parallel to a pair's row, make degenerate active sets: ~1e-7 off), within 1e-6 and at most
    its cost in the output points' velocities (the tested answer is the exact one)."""
    J = [m.output_jacobian(x) @ m.g(x) for m, x in zip(models, states)]
    cost = lambda v: sum(np.sum((Ji @ (vi - ui)) ** 2) for Ji, vi, ui in zip(J, v, u_nom))
    if np.max(np.abs(u - u_ref)) > atol:
        assert cost(u) <= cost(u_ref) * (1 + 1e-12) + 1e-15
        w, w_ref = ([Ji @ vi for Ji, vi in zip(J, v)] for v in (u, u_ref))  # m/s (omega is w / l_p)
        np.testing.assert_allclose(w, w_ref, rtol=0, atol=1e-6)


def jammed_crowd(rng, rows, cols, gap, kinds=(UNI, SI)):
    """rows x cols robots of `kinds` on a jittered hexagonal lattice `gap` apart (just outside the
    safety radius) around the arena's centre, each driven at the centre beyond its limits."""
    models, states, u = [], [], np.zeros((rows * cols, 2))
    for k in range(rows * cols):
        r, q = divmod(k, cols)
        p = np.array([(q - (cols - 1) / 2 + 0.5 * (r % 2)) * gap, (r - (rows - 1) / 2) * gap * np.sqrt(0.75)])
        p += rng.uniform(-0.004, 0.004, 2)
        m = kinds[0] if rng.random() < 0.5 else kinds[-1]
        x = m.state_from_output(p, rng.uniform(-np.pi, np.pi))
        models.append(m)
        states.append(x)
        u[k] = np.linalg.solve(m.output_jacobian(x) @ m.g(x), -p) * rng.uniform(2.0, 5.0)
    return models, states, u


@pytest.mark.parametrize("seed", range(40))
def test_decomposed_filter_returns_the_whole_team_inputs(seed):
    rng = np.random.default_rng(seed)
    n = int(rng.integers(2, 40))
    models, states, u = random_team(rng, n, spread=rng.choice([0.15, 0.4, 1.0]))
    u_whole, info_whole = WHOLE(models, states, u)
    u_split, info_split = SPLIT(models, states, u)
    assert info_split["status"] == info_whole["status"] == "ok" and info_whole["qp"]
    assert_same_answer(u_split, u_whole, models, states, u)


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
    G[0, [0, 2]] = 1.0  # robots 0, 1
    G[1, [3, 7]] = 1.0  # robots 1, 3
    G[2, [4]] = 1.0  # robot 2 alone
    assert [c.tolist() for c in clusters(G, 5)] == [[0, 1, 3], [2], [4]]


@pytest.mark.parametrize("seed", range(8))
def test_a_large_cluster_solved_sparse_gives_the_whole_team_inputs(seed, monkeypatch):
    """A crowded team of 30-60 robots is one cluster of >= SPARSE_FROM variables: PIQP's sparse solver."""
    import mrta.sim.safety_qp as safety

    used = []
    real = safety._solve_duals
    monkeypatch.setattr(safety, "_solve_duals", lambda *a: used.append(a[-1]) or real(*a))
    rng = np.random.default_rng(100 + seed)
    models, states, u = random_team(rng, int(rng.integers(30, 60)), spread=0.3)
    u_whole, info_whole = WHOLE(models, states, u)
    used.clear()
    u_split, info_split = SPLIT(models, states, u)
    assert info_split["status"] == info_whole["status"] == "ok"
    assert True in used  # the sparse path ran
    assert_same_answer(u_split, u_whole, models, states, u)


def test_a_box_row_joins_the_qp_once_the_answer_violates_it():
    """A drives into B, parked inside the safety radius: B's share of the escape is beyond its top speed.

    B's box rows are not close to binding at its nominal (zero) input, so they join only after the first
    round's answer breaks them; the second round's answer is the whole-team QP's, within B's box."""
    states, models = [np.array([0.0, 0.0]), np.array([0.14, 0.0])], [SI, SI]
    u = np.array([[0.2, 0.0], [0.0, 0.0]])
    u_split, info = SPLIT(models, states, u)
    assert info["status"] == "ok" and info["n_qps"] >= 2
    assert np.all(np.abs(u_split) <= SI.u_max + 1e-12) and u_split[1, 0] > 0.19  # B escapes at about full speed
    np.testing.assert_allclose(u_split, WHOLE(models, states, u)[0], rtol=0, atol=1e-9)


def test_a_jammed_crowd_gives_the_whole_team_inputs(monkeypatch):
    """96 quadcopters driven at one point until they jam (the filter closing the loop, 80 steps): more rows bind
    than there are inputs, a degenerate active set with no closed-form polish; the lazy, decomposed answer is
    still the whole team's, and certified exact (the multipliers' polish)."""
    import mrta.sim.safety_qp as qp

    # quadcopters: a unicycle's body rows (its centre moves only along its heading) leave a jam no input
    world = World([f"r{k}" for k in range(96)], *jammed_crowd(np.random.default_rng(200), 8, 12, 0.25, (SI,))[:2])

    def at_the_centre(w):
        return np.array(
            [
                np.clip(np.linalg.solve(m.output_jacobian(x) @ m.g(x), -2.0 * m.output(x)), -m.u_max, m.u_max)
                for m, x in zip(w.models, w.states)
            ]
        )

    filt = create_safety_filter()
    for _ in range(80):
        u, info = filt(world.models, world.states, at_the_centre(world))
        assert info["status"] == "ok"
        world.step(u, DT)
    binding = []  # per polished QP: (rows binding at PIQP's answer, unknowns)
    real = qp._polish_exact
    monkeypatch.setattr(
        qp,
        "_polish_exact",
        lambda w, w_nom, rows, *a: (
            binding.append((int(np.sum(rows.lhs(w) >= rows.h - 1e-7)), w.size)) or real(w, w_nom, rows, *a)
        ),
    )
    u = at_the_centre(world)
    u_split, info_split = SPLIT(world.models, world.states, u)
    assert any(rows > unknowns for rows, unknowns in binding)
    u_whole, info_whole = WHOLE(world.models, world.states, u)
    assert info_split["status"] == info_whole["status"] == "ok" and info_split["largest_qp"] >= 90
    assert info_split["exact"]
    np.testing.assert_allclose(u_split, u_whole, rtol=0, atol=1e-8)


def test_a_crowd_too_tight_to_escape_falls_back_to_zero_like_the_whole_team():
    """60 robots 0.2 m apart: every pair must separate at its margin at once, which the edge robots cannot
    do at their top speed; the lazy QP finds the infeasibility too and the team stops (never NaN)."""
    models, states, u = jammed_crowd(np.random.default_rng(5), 6, 10, gap=0.2)
    for filt in (SPLIT, WHOLE):
        out, info = filt(models, states, u)
        assert info["status"] == "fallback" and info["solver_status"] == "PIQP_PRIMAL_INFEASIBLE"
        np.testing.assert_array_equal(out, np.zeros((60, 2)))


def test_pairs_too_far_apart_to_bind_are_dropped_before_their_rows_are_built():
    """pair_blocks(drop_redundant=True) keeps every pair row _redundant keeps, bit for bit, and builds fewer."""
    from mrta.sim.safety_qp import _redundant
    from mrta.sim.team_rows import RowSpec, output_maps, pair_blocks

    spec = RowSpec(0.15, 5.0, 0.08)
    dropped = 0
    for seed in range(20):
        rng = np.random.default_rng(300 + seed)
        models, states, _ = random_team(rng, int(rng.integers(2, 60)), spread=rng.choice([0.15, 0.4, 1.0]))
        p, J, c = output_maps(models, states)
        u_lim, d = np.array([m.u_max for m in models]), rng.uniform(0.0, 0.1, len(models))
        c = rng.normal(0.0, 0.02, c.shape)  # some drift, which the early test must allow for
        full, early = (
            pair_blocks(p, c, J, u_lim, 0.17, 100.0, True, 1.0, d, spec, drop_redundant=flag) for flag in (False, True)
        )
        kept_full, kept_early = (r.take(~_redundant(r, J, u_lim)) for r in (full, early))
        for f in ("a", "ga", "b", "gb", "h"):
            np.testing.assert_array_equal(getattr(kept_early, f), getattr(kept_full, f))
        dropped += len(full) - len(early)
    assert dropped > 0


def test_a_small_teams_plain_float_rows_decide_and_solve_as_the_numpy_rows(monkeypatch):
    """Up to FLOAT_CHECK_UP_TO robots the team's rows are built in plain floats (the robots' own arithmetic)
    first: on random small teams (safe and unsafe nominals, some robots near walls) a nominal that passes
    comes back as the numpy rows' path returns it, bit for bit, and without building a numpy row; an unsafe
    one is projected on the float rows (no numpy row either) to the numpy rows' answer within rounding, or,
    with the active-set path off, goes to the numpy rows. A disturbance margin per kind and a wall bound too."""
    import mrta.sim.safety as safety

    margins = dict(disturbance_margin={"unicycle": 0.03}, boundary_disturbance={"single_integrator": 0.1})
    filters = [SPLIT, ACTIVE, create_safety_filter(**margins), create_safety_filter(**margins, active_set=False)]
    cases = []
    for seed in range(80):
        rng = np.random.default_rng(400 + seed)
        models, states, u = random_team(
            rng, int(rng.integers(1, safety.FLOAT_CHECK_UP_TO + 1)), spread=rng.choice([0.15, 0.4, 1.0])
        )
        cases.append((seed % 4, models, states, u * rng.choice([0.02, 0.2, 1.0])))
    built = []  # one entry per team whose numpy rows were built
    real = safety.pair_blocks
    # the pair rows' (the body rows are built from the same function, with radii)
    monkeypatch.setattr(
        safety, "pair_blocks", lambda *a, **k: (built.append(1) if k.get("radii") is None else None) or real(*a, **k)
    )
    fast = [filters[f](m, s, u) for f, m, s, u in cases]
    rows_built_fast = len(built)
    monkeypatch.setattr(safety, "FLOAT_CHECK_UP_TO", 0)
    rows = [filters[f](m, s, u) for f, m, s, u in cases]
    for (f, *_), (u_fast, i_fast), (u_rows, i_rows) in zip(cases, fast, rows):
        assert i_fast["qp"] == i_rows["qp"] and i_fast["status"] == i_rows["status"] == "ok"
        if i_rows["qp"]:
            np.testing.assert_allclose(u_fast, u_rows, rtol=0, atol=1e-12)
            assert ("active_rows" in i_fast) == (f in (1, 2))  # projected on the float rows
        else:
            np.testing.assert_array_equal(u_fast, u_rows)
    passed = sum(not i["qp"] for _, i in rows)
    assert 0 < passed < len(cases)  # both decisions were taken
    piqp_filtered = sum(i["qp"] for (f, *_), (_, i) in zip(cases, rows) if f in (0, 3))
    assert 0 < piqp_filtered and rows_built_fast == piqp_filtered  # numpy rows only for the PIQP path


# The active-set projection (mrta.sim.projection), the default path, against the whole-team reference.


@pytest.mark.parametrize("seed", range(40))
def test_the_active_set_projection_returns_the_whole_team_inputs(seed):
    """Random teams of 2-40 robots, crowded or spread, nominals beyond the limits: certified (up to
    ACTIVE_SET_UP_TO robots the whole team's QP; beyond, the lazy clusters' QPs), and PIQP's answer."""
    from mrta.sim.safety_qp import ACTIVE_SET_UP_TO

    rng = np.random.default_rng(500 + seed)
    models, states, u = random_team(rng, int(rng.integers(2, 40)), spread=rng.choice([0.15, 0.4, 1.0]))
    u_whole, info_whole = WHOLE(models, states, u)
    u_active, info = ACTIVE(models, states, u)
    assert info["status"] == info_whole["status"] == "ok" and info_whole["qp"]
    if len(models) <= ACTIVE_SET_UP_TO:
        assert info["n_qps"] == 0 and info["active_rows"] > 0  # no PIQP QP: the projection certified its answer
    assert_same_answer(u_active, u_whole, models, states, u)


@pytest.mark.timeout(900)  # ~50 s at load 20, past the 180 s default when loaded more
def test_the_active_set_projection_on_a_jammed_crowd_is_degenerate_and_exact(monkeypatch):
    """The jammed crowd of the lazy test (96 quadcopters driven at one point, 80 steps), projected as one QP: more
    rows bind at the optimum than the active set holds (dependent rows: each enters only by an exchange), and
    the answer is the whole team's; by default (a crowd: beyond ACTIVE_SET_UP_TO robots, and many rows near
    binding) the lazy clusters' too."""
    import mrta.sim.safety_qp as safety_qp

    default = create_safety_filter(eps=1e-11)
    monkeypatch.setattr(safety_qp, "ACTIVE_SET_UP_TO", 1000)
    # quadcopters: a unicycle's body rows (its centre moves only along its heading) leave a jam no input
    world = World([f"r{k}" for k in range(96)], *jammed_crowd(np.random.default_rng(200), 8, 12, 0.25, (SI,))[:2])

    def at_the_centre(w):
        return np.array(
            [
                np.clip(np.linalg.solve(m.output_jacobian(x) @ m.g(x), -2.0 * m.output(x)), -m.u_max, m.u_max)
                for m, x in zip(w.models, w.states)
            ]
        )

    for _ in range(80):
        u, info = ACTIVE(world.models, world.states, at_the_centre(world))
        assert info["status"] == "ok"
        world.step(u, DT)
    u = at_the_centre(world)
    u_active, info = ACTIVE(world.models, world.states, u)
    u_whole, info_whole = WHOLE(world.models, world.states, u)
    assert info["status"] == info_whole["status"] == "ok" and info["n_qps"] == 0
    np.testing.assert_allclose(u_active, u_whole, rtol=0, atol=1e-8)
    monkeypatch.undo()
    u_default, info_default = default(world.models, world.states, u)
    assert info_default["status"] == "ok" and "active_rows" not in info_default
    np.testing.assert_allclose(u_default, u_whole, rtol=0, atol=1e-8)
    from mrta.sim.safety_qp import _project

    rows = _team_rows(world.models, world.states, u)
    w, active = _project(_w_nominal(world.models, world.states, u), rows)
    binding = int(np.sum(rows.lhs(w) >= rows.h - 1e-9))
    assert binding > len(active)


def test_a_spread_team_beyond_active_set_up_to_is_projected_whole():
    """64 robots on a grid 0.29 m apart (team64's), each driven at its right-hand neighbour: more robots than
    ACTIVE_SET_UP_TO but few pair rows near binding, so the whole team's QP goes to the projection (no PIQP
    QP, no lazy rounds), and its answer is the whole-team reference's."""
    from mrta.sim.safety_qp import ACTIVE_SET_UP_TO, NEAR_SLACK, PROJECT_NEAR_ROWS_UP_TO

    points = [np.array([-1.35 + 0.29 * (k % 10), -0.87 + 0.29 * (k // 10)]) for k in range(64)]
    models = [UNI if k % 2 == 0 else SI for k in range(64)]
    states = [m.state_from_output(q, 0.0) for m, q in zip(models, points)]
    u = np.array([np.linalg.solve(m.output_jacobian(x) @ m.g(x), [0.3, 0.0]) for m, x in zip(models, states)])
    rows = _team_rows(models, states, u)
    w_nom = _w_nominal(models, states, u)
    near = int(np.sum((rows.a != rows.b) & (rows.lhs(w_nom) > rows.h - NEAR_SLACK)))
    assert len(models) > ACTIVE_SET_UP_TO and 0 < near <= PROJECT_NEAR_ROWS_UP_TO
    u_active, info = ACTIVE(models, states, u)
    u_whole, info_whole = WHOLE(models, states, u)
    assert info["status"] == info_whole["status"] == "ok" and info_whole["qp"]
    assert info["n_qps"] == 0 and info["active_rows"] > 0  # the whole team projected, certified
    np.testing.assert_allclose(u_active, u_whole, rtol=0, atol=1e-9)


def test_the_active_set_projection_hands_an_infeasible_crowd_to_piqp():
    """The crowd too tight to escape: the projection finds no exchange for a dependent violated row
    (INFEASIBLE), and PIQP, the reference, decides: the team stops, as with the whole-team QP."""
    from mrta.sim.projection import INFEASIBLE, project

    models, states, u = jammed_crowd(np.random.default_rng(5), 6, 10, gap=0.2)
    rows = _team_rows(models, states, u)
    status, _, _ = project(_w_nominal(models, states, u), rows.a, rows.ga, rows.b, rows.gb, rows.h, 10_000)
    assert status == INFEASIBLE
    out, info = ACTIVE(models, states, u)
    assert info["status"] == "fallback" and info["solver_status"] == "PIQP_PRIMAL_INFEASIBLE"
    np.testing.assert_array_equal(out, np.zeros((60, 2)))


def test_a_box_row_and_a_wall_row_join_the_projection():
    """A drives B, parked inside the safety radius, into a wall: B's escape needs more than its top speed
    along the pair and the wall blocks it; the answer is the whole team's, within both robots' boxes."""
    states, models = [np.array([1.2, 0.0]), np.array([1.34, 0.0])], [SI, SI]
    u = np.array([[0.2, 0.0], [0.0, 0.0]])
    u_active, info = ACTIVE(models, states, u)
    assert info["status"] == "ok" and info["n_qps"] == 0 and info["active_rows"] >= 2
    assert np.all(np.abs(u_active) <= SI.u_max + 1e-12)
    np.testing.assert_allclose(u_active, WHOLE(models, states, u)[0], rtol=0, atol=1e-9)


def test_an_answer_the_projection_cannot_certify_goes_to_piqp(monkeypatch):
    """Out of exchanges (max_steps): GAVE_UP, and the lazy PIQP clusters give the whole team's answer."""
    import mrta.sim.projection as projection
    from mrta.sim.projection import GAVE_UP

    rng = np.random.default_rng(9)
    models, states, u = random_team(rng, 12, spread=0.15)
    rows = _team_rows(models, states, u)
    assert projection.project(_w_nominal(models, states, u), rows.a, rows.ga, rows.b, rows.gb, rows.h, 1)[0] == GAVE_UP
    real = projection.project
    monkeypatch.setattr(projection, "project", lambda *a: real(*a[:-1], 1))
    u_active, info = ACTIVE(models, states, u)
    assert info["status"] == "ok" and info["n_qps"] >= 1 and "active_rows" not in info
    np.testing.assert_allclose(u_active, WHOLE(models, states, u)[0], rtol=0, atol=1e-9)


@pytest.mark.parametrize("seed", range(30))
def test_the_projection_is_piqps_optimum_on_random_sparse_rows(seed):
    """Random sparse rows (pairs and one-robot rows, some repeated, some parallel, some far from binding)
    around a random point: a SOLVED answer is PIQP's (polished) optimum; INFEASIBLE only where PIQP finds none."""
    from mrta.sim.projection import INFEASIBLE, SOLVED, project
    from mrta.sim.safety_qp import _polish, _Rows, _solve

    rng = np.random.default_rng(600 + seed)
    n, R = int(rng.integers(1, 8)), int(rng.integers(1, 30))
    a, b = rng.integers(0, n, R), rng.integers(0, n, R)
    ga, gb = rng.normal(size=(R, 2)), rng.normal(size=(R, 2))
    one = rng.random(R) < 0.4
    b[one], gb[one] = a[one], 0.0
    h = rng.normal(size=R) * rng.choice([0.1, 1.0])
    dup = rng.integers(0, R, R // 4)  # repeated and scaled rows: dependent ones
    a, b = np.concatenate([a, a[dup]]), np.concatenate([b, b[dup]])
    scale = rng.choice([1.0, 2.0], len(dup))[:, None]
    ga, gb, h = (
        np.concatenate([ga, ga[dup] * scale]),
        np.concatenate([gb, gb[dup] * scale]),
        np.concatenate([h, h[dup] * scale[:, 0]]),
    )
    rows = _Rows(a, ga, b, gb, h)
    w0 = rng.normal(size=(n, 2))
    status, w, active = project(w0, a, ga, b, gb, h, 10_000)
    st, ref = _solve(w0.ravel(), rows.dense(n), h, 1e-11)
    if status == SOLVED:
        assert st.name == "PIQP_SOLVED"
        np.testing.assert_allclose(w, _polish(ref.reshape(n, 2), w0, rows), rtol=0, atol=1e-7)
        assert np.all(rows.lhs(w) <= h + 1e-10)
    else:
        assert status == INFEASIBLE and st.name == "PIQP_PRIMAL_INFEASIBLE"


def _w_nominal(models, states, u):
    from mrta.sim.team_rows import output_maps

    return np.einsum("nij,nj->ni", output_maps(models, states)[1], u)


def _team_rows(models, states, u):
    """The default filter's rows for these robots (pairs, walls, box), none dropped."""
    from mrta.sim.safety_qp import _Rows
    from mrta.sim.team_rows import RowSpec, boundary_blocks, box_blocks, output_maps, pair_blocks

    p, J, c = output_maps(models, states)
    u_lim, d = np.array([m.u_max for m in models]), np.full(len(models), 0.05)
    spec = RowSpec(0.15, 5.0, 0.08)
    return _Rows.concat(
        [
            pair_blocks(p, c, J, u_lim, 0.17, 100.0, True, 1.0, d, spec),
            boundary_blocks(p, c, J, u_lim, Arena(), 0.055, 40.0, True, d, spec),
            box_blocks(np.linalg.inv(J), u_lim),
        ]
    )
