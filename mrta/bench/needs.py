"""`mrta bench needs`: the MIQP with head counts and requirements (docs/method.md sec. 12) against the same
instances without them, exactness against enumeration and the anchors, the claim as PASS/MISS.

Instances: the paper-like 10x5 family (`random_problem`). "moderate" needs: every task at least one robot
and at most three, a camera on ~60% of the robots and a payload of 0-2 kg, task 0 needing two cameras and
task 1 2 kg; "binding": cameras on ~40%, both requirements 3 and task 2 at least two robots (the
unconstrained optimum violates them: the cameras are a capable head count the flow meets, the payloads of
1 and 2 kg may still need branching). Each solve is timed REPEATS times after a warm-up, the least kept.
Target: with the needs, the 10x5 median within 2x of the same instances without them. Exactness and the
anchors also with random batteries' terms (docs/method.md sec. 13: hard rows, disallowed top tasks).
"""

from __future__ import annotations

import json
import time

import numpy as np

from mrta.allocator import miqp
from mrta.allocator.enumerate import solve_by_enumeration
from mrta.allocator.problem import Needs, Problem
from mrta.allocator.random_instances import random_problem, with_charges, with_needs
from mrta.bench import anchors

RATIO_TARGET = 2.0
REL = 1e-6


def family_needs(rng: np.random.Generator, family: str, N: int = 10, M: int = 5) -> Needs:
    """The needs of one instance of a family ("moderate" or "binding")."""
    camera_share, need = (0.6, 2.0) if family == "moderate" else (0.4, 3.0)
    cap = np.stack([rng.uniform(size=N) < camera_share, rng.choice([0.0, 1.0, 2.0], size=N)], axis=1).astype(float)
    req = np.zeros((M, 2))
    req[0, 0], req[1, 1] = need, need
    n_min = np.ones(M, dtype=int)
    if family == "binding":
        n_min[2] = 2
    return Needs.build(N, M, n_min, np.full(M, 3), cap, req)


# Each solve is timed this many times, the least kept: on a loaded shared host a preemption then falls
# on one repeat, not on the figure (the same for the instances with and without the needs).
REPEATS = 3


def _timed(problem: Problem, engine: str = "native"):
    best = float("inf")
    for _ in range(REPEATS):
        t0 = time.perf_counter()
        sol = miqp.solve(problem, engine=engine)
        best = min(best, time.perf_counter() - t0)
    return sol, best


def timing(family: str, instances: int, seed: int) -> dict:
    rng = np.random.default_rng(seed)
    plain: list[float] = []
    needed: list[float] = []
    statuses: dict[str, int] = {}
    for _ in range(instances):
        p = random_problem(rng, 10, 5)
        q = Problem.build(p.Lg, p.r, p.s, p.u_max, p.pi_star, p.T, p.params, needs=family_needs(rng, family))
        plain.append(_timed(p)[1])
        sol, t = _timed(q)
        needed.append(t)
        statuses[sol.status] = statuses.get(sol.status, 0) + 1
    ratio = float(np.median(needed) / np.median(plain))
    return {
        "plain_median_ms": 1e3 * float(np.median(plain)),
        "needs_median_ms": 1e3 * float(np.median(needed)),
        "needs_p99_ms": 1e3 * float(np.percentile(needed, 99)),
        "ratio": ratio,
        "statuses": statuses,
    }


def exactness(instances: int, seed: int, charges: bool = False) -> dict:
    """Random needs (`with_needs`) on small instances, and with `charges` random batteries' terms
    (`with_charges`, docs/method.md sec. 13) too: both engines against enumeration."""
    rng = np.random.default_rng(seed + 1 + charges)
    agree = total = 0
    for _ in range(instances):
        N, M = int(rng.integers(2, 6)), int(rng.integers(2, 4))
        problem = with_needs(rng, random_problem(rng, N, M))
        problem = with_charges(rng, problem) if charges else problem
        truth = solve_by_enumeration(problem)
        for engine in ("native", "piqp"):
            ours = miqp.solve(problem, engine=engine)
            total += 1
            if truth.status == "infeasible":
                agree += ours.status == "infeasible"
            else:
                agree += ours.status == "optimal" and abs(ours.objective - truth.objective) <= REL * max(
                    1.0, abs(truth.objective)
                )
    return {"agree": agree, "total": total}


def anchor_check(instances: int, seed: int, charges: bool = False) -> dict:
    """The binding family's first instances (with `charges`, random batteries' terms too): Gurobi's and SCIP's
    objectives against ours (within 1e-4)."""
    out = {}
    for name, solve in (("gurobi", anchors.solve_gurobi), ("scip", anchors.solve_scip)):
        if not anchors.available()[name]:
            out[name] = "unavailable"
            continue
        same = 0
        r = np.random.default_rng(seed)
        for _ in range(instances):
            p = random_problem(r, 10, 5)
            q = Problem.build(p.Lg, p.r, p.s, p.u_max, p.pi_star, p.T, p.params, needs=family_needs(r, "binding"))
            q = with_charges(r, q) if charges else q
            ours, theirs = miqp.solve(q), solve(q, time_limit=30.0)
            if ours.status != "optimal":
                same += theirs.status == "infeasible"
                continue
            same += theirs.status == "optimal" and theirs.objective >= ours.objective - 1e-4 * max(1.0, ours.objective)
        out[name] = f"{same}/{instances} agree (theirs never below ours by > 1e-4)"
    return out


def main(args) -> int:
    instances = args.instances or (30 if args.quick else 200)
    miqp.warm_up()
    figures: dict = {"instances": instances}
    print(f"MIQP with head counts and requirements, 10x5, {instances} instances (seed {args.seed}):")
    for family in ("moderate", "binding"):
        f = timing(family, instances, args.seed)
        figures[family] = f
        verdict = "PASS" if f["ratio"] <= RATIO_TARGET else "MISS"
        print(
            f"  {family:9s} without {f['plain_median_ms']:.3f} ms, with {f['needs_median_ms']:.3f} ms median "
            f"(p99 {f['needs_p99_ms']:.2f} ms): {f['ratio']:.2f}x, target <= {RATIO_TARGET:g}x  {verdict}  "
            f"statuses {f['statuses']}"
        )
    for charges, key, what in ((False, "", "random needs"), (True, "_charges", "random needs and charge rows")):
        ex = exactness(10 if args.quick else 60, args.seed, charges)
        figures["exactness" + key] = ex
        print(f"  exact against enumeration ({what}, both engines): {ex['agree']}/{ex['total']}")
        an = anchor_check(2 if args.quick else 5, args.seed, charges)
        figures["anchors" + key] = an
        for name, text in an.items():
            print(f"  {name}{' with charge rows' if charges else ''}: {text}")
    if args.json:
        with open(args.json, "w", encoding="utf-8") as fh:
            json.dump(figures, fh, indent=2)
    # an answer off enumeration is our bug, as in `mrta bench solver`: exit status 1
    return 0 if all(figures[k]["agree"] == figures[k]["total"] for k in ("exactness", "exactness_charges")) else 1
