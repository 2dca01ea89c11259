"""`mrta solve`'s answer (the instance JSON path, solve_instance) on degenerate and badly scaled instances, against
the independent reference of qp_reference.py (Clarabel and HiGHS per pair, every alpha enumerated).

Wider than test_exact_wide's family, and drawn as JSON: l 1e-9..1, kappa 1.6..1e4, delta_max 1e-3..1e6 (the
file's bound), rows scaled 1e-3..1e2, and in each draw one degeneracy: robots on their goals (zero rows),
every robot on one spot, every task on one goal, rows asking less than nothing (negative r), every
specialization zero, one robot with none, a task weighted zero. An outside sweep of 1,300 such draws found no
disagreement; this keeps them checked.
"""

from __future__ import annotations

import json
import math

import numpy as np
from hypothesis import HealthCheck, assume, given, seed, settings
from hypothesis import strategies as st
from kit import qp_reference

from mrta.allocator import miqp
from mrta.allocator.instance_json import parse_instance, solve_instance

Reference = qp_reference().Reference
KINDS = ("zero rows", "one spot", "one goal", "negative rows", "no specialization", "one robot without", "plain")


def _log(rng, lo, hi):
    return float(np.exp(rng.uniform(np.log(lo), np.log(hi))))


@st.composite
def degenerate_instances(draw):
    N, M = draw(st.integers(1, 4)), draw(st.integers(1, 5))
    kind = draw(st.sampled_from(KINDS))
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    pos = rng.uniform([-1.6, -1.0], [1.6, 1.0], size=(N, 2))
    goals = rng.uniform([-1.6, -1.0], [1.6, 1.0], size=(M, 2))
    if kind == "zero rows":
        pos[: min(N, M)] = goals[: min(N, M)]
    elif kind == "one spot":
        pos[:] = pos[0]
    elif kind == "one goal":
        goals[:] = goals[0]
    diff = pos[:, None, :] - goals[None, :, :]
    Lg = -2.0 * diff
    robust = np.sum(np.abs(Lg) * rng.uniform(0.0, 0.1, size=(N, 1, 2)), axis=2)
    r = _log(rng, 1e-3, 1e2) * np.sum(diff**2, axis=2) + robust
    if kind == "negative rows":
        r = r - rng.uniform(0.0, 1.0, size=r.shape)
    s = rng.uniform(size=(N, M))
    s[rng.uniform(size=(N, M)) < 0.4] = 0.0
    if kind == "no specialization":
        s[:] = 0.0
    elif kind == "one robot without":
        s[0] = 0.0
    pi = rng.dirichlet(np.ones(M))
    if rng.uniform() < 0.3:
        pi[rng.integers(M)] = 0.0
    u_max = np.where((rng.uniform(size=N) < 0.5)[:, None], [0.3, 0.3], [0.2, 3.6])
    data = {
        "C": _log(rng, 1.0, 1e6),
        "l": _log(rng, 1e-9, 1.0),
        "kappa": _log(rng, 1.6, 1e4),
        "delta_max": _log(rng, 1e-3, 1e6),
        "pi_star": pi.tolist(),
        "T": rng.uniform(0.0, 2.0, size=M).tolist(),
        "robots": [
            {"s": s[i].tolist(), "u_max": u_max[i].tolist(), "Lg": Lg[i].tolist(), "r": r[i].tolist()} for i in range(N)
        ],
    }
    return json.loads(json.dumps(data))  # what a file holds


@seed(5)
@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much])
@given(degenerate_instances())
def test_mrta_solve_reaches_the_reference_optimum_on_degenerate_instances(data):
    problem, _ = parse_instance(data)
    ref = Reference(problem)
    assume(not ref.ambiguous)
    best, out = ref.optimum(), solve_instance(data)
    assert all(math.isfinite(v) for row in out["u"] + out["delta"] for v in row)  # never a NaN to a robot
    if len(ref.hopeless) == problem.n_robots:
        assert out["status"] == "infeasible"
        return
    assert out["status"] == ("infeasible" if ref.hopeless else "optimal"), out["stats"]
    assert sorted(out.get("infeasible_robots", [])) == ref.hopeless
    assert best - 1e-7 * max(1.0, abs(best)) - 1e-9 <= out["objective"]
    assert out["objective"] <= best + 1e-6 * abs(best) + miqp.ABS_GAP + 1e-9
    np.testing.assert_array_equal(np.sum(out["alpha"], axis=1) <= 1, True)  # at most one top task per robot
