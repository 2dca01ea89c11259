"""`mrta bench solver --families`: both engines, Gurobi and SCIP on three instance families, with targets.

Families (`mrta.allocator.instances`): "paper" (the scenarios' go-to-goal unicycles), "adversarial"
(arbitrary rows and scales) and "wide" (issue 21: parameters over decades, sparse specializations, a
task no robot may do, robust terms, mixed limits). Every solver gets the same instances; each solve is
timed once (perf_counter around the call) after one untimed warm-up, each engine over all of a size's
instances in its own loop: timed between Gurobi's or PIQP's solves, our solve ran on caches they had filled
(about 1.7x its CPU time at wide 10x5).

Exactness, per instance: both engines with one status ("optimal", or "infeasible" for the same robots)
and objectives within REL_TOL (the search's own gap), our objective equal to the exact re-evaluation of
our allocation (per-robot PIQP QPs), and no anchor's rounded allocation better by more than REL_TOL. Gurobi is timed two ways: build + optimize() wall time, and its
own `m.Runtime` (the model already built, one environment reused); the 30x target divides by the latter.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable

import numpy as np

from mrta.allocator import miqp
from mrta.allocator.pair_batch import PairCache
from mrta.allocator.problem import Problem
from mrta.allocator.random_instances import adversarial_problem, random_problem, random_team, team_problem, wide_problem
from mrta.bench import anchors
from mrta.bench.solver_checks import ExactEvaluator, _worse
from mrta.bench.solver_runs import _step_team

FAMILIES: dict[str, Callable[..., Problem]] = {
    "paper": random_problem,
    "adversarial": adversarial_problem,
    "wide": wide_problem,
}
SIZES = [(10, 5), (40, 6), (100, 10), (1000, 20)]
INSTANCES = {(1000, 20): 10}  # else the run's instance count
SCIP_INSTANCES = 2  # SCIP takes seconds per instance: the first few at the smallest size only
TIME_LIMIT_S = 20.0
TARGET_MEDIAN_MS = {(10, 5): 1.0, (40, 6): 3.0, (100, 10): 8.0, (1000, 20): 33.0}
TARGET_P99_MS = {(1000, 20): 66.0}
GUROBI_RATIO = 30.0
MOVING = (1000, 20)  # the moving team's size
MOVING_STEPS, QUICK_MOVING_STEPS = 100, 20
SEQUENCE_CHECK_EVERY = 10


def _timed(problem, engine):
    """(solution, wall s, this thread's CPU s): on a loaded machine the CPU time is the steadier figure."""
    t0, c0 = time.perf_counter(), time.thread_time()
    sol = miqp.solve(problem, engine=engine)
    return sol, time.perf_counter() - t0, time.thread_time() - c0


def _instance(problem, timed: dict, use: dict, scip: bool) -> dict:
    """One instance's record: both engines' timings (`timed`: engine -> (solution, wall s, CPU s)), the exactness
    verdict, and the anchors' timings."""
    (nat, t_nat, c_nat), (alt, t_alt, c_alt) = timed["native"], timed["piqp"]
    ev = ExactEvaluator(problem)
    # exact: both engines proven within the search's gap (REL_TOL) of each other, our value that of our allocation
    agree = nat.status == alt.status and nat.infeasible_robots == alt.infeasible_robots
    exact = agree and nat.status in ("optimal", "infeasible") and not _worse(nat.objective, alt.objective)
    exact = exact and not _worse(alt.objective, nat.objective)
    if nat.status == "optimal":
        exact = exact and not _worse(ev(nat.top), nat.objective) and not _worse(nat.objective, ev(nat.top))
    rec = {"native_s": t_nat, "piqp_s": t_alt, "native_cpu_s": c_nat, "piqp_cpu_s": c_alt, "status": nat.status}
    for name in ("gurobi", "scip"):
        if not use[name] or (name == "scip" and not scip):
            continue
        res = (anchors.solve_gurobi if name == "gurobi" else anchors.solve_scip)(problem, time_limit=TIME_LIMIT_S)
        rec[name] = {"status": res.status, "build_s": res.build_time_s, "solve_s": res.solve_time_s}
        rec[name]["runtime_s"] = res.info.get("runtime_s")
        if nat.status == "optimal" and res.has_solution and _worse(nat.objective, ev(res.top)):
            exact = False  # the anchor found a better allocation
    rec["exact"] = bool(exact)
    return rec


def _ms(values, q):
    v = [x for x in values if x is not None and np.isfinite(x)]
    return None if not v else 1e3 * float(np.percentile(v, q))


def bench_family(name: str, N: int, M: int, n: int, rng, use: dict) -> dict:
    problems = [FAMILIES[name](rng, N, M) for _ in range(n)]
    timed = {e: [_timed(p, e) for p in problems] for e in ("native", "piqp")}  # each engine in its own loop
    recs = [
        _instance(p, {e: timed[e][k] for e in timed}, use, scip=k < SCIP_INSTANCES and N * M <= 50)
        for k, p in enumerate(problems)
    ]
    out = {"family": name, "N": N, "M": M, "instances": n, "exact": sum(r["exact"] for r in recs)}
    for key in ("native_s", "piqp_s", "native_cpu_s", "piqp_cpu_s"):
        out[key[:-2] + "_ms"] = (_ms([r[key] for r in recs], 50), _ms([r[key] for r in recs], 99))
    for a in ("gurobi", "scip"):
        ran = [r[a] for r in recs if a in r and r[a]["status"] in ("optimal", "time_limit", "infeasible")]
        if not ran:
            refused = [r[a]["status"] for r in recs if a in r]
            out[a] = {"note": refused[0] if refused else "not run"}
            continue
        total = [x["build_s"] + x["solve_s"] for x in ran]
        own = [x["runtime_s"] if a == "gurobi" else x["solve_s"] for x in ran]
        out[a] = {
            "n": len(ran),
            "build_solve_ms": _ms(total, 50),
            "runtime_ms": _ms(own, 50),
            "build_solve_p99_ms": _ms(total, 99),
            "runtime_p99_ms": _ms(own, 99),
        }
    return out


def bench_moving(N: int, M: int, steps: int, rng, check_every: int = SEQUENCE_CHECK_EVERY) -> dict:
    """A moving paper-like team, each step seeded with the last allocation and cached (as the allocator solves): the
    per-step latency at scale. Exact: every check_every-th step against an unseeded solve of the same step
    and the exact re-evaluation of our allocation."""
    states, goals, s = random_team(rng, N, M)
    top, times, cpus, checked, exact = None, [], [], 0, 0
    cache = PairCache()  # the pairs' multipliers step to step, as the allocator keeps them
    for k in range(steps):
        problem = team_problem(states, goals, s)
        t0, c0 = time.perf_counter(), time.thread_time()
        sol = miqp.solve(problem, seed_top=None if top is None else top.tolist(), cache=cache)
        times.append(time.perf_counter() - t0)
        cpus.append(time.thread_time() - c0)
        if k % check_every == 0:
            cold = miqp.solve(problem)
            ok = sol.status == cold.status == "optimal" and not _worse(sol.objective, cold.objective)
            ok = (
                ok
                and not _worse(cold.objective, sol.objective)
                and not _worse(ExactEvaluator(problem)(sol.top), sol.objective)
            )
            checked, exact = checked + 1, exact + ok
        top = sol.top if sol.status == "optimal" else top
        states = _step_team(rng, states, goals, top if top is not None else sol.top)
    empty = {"note": "-"}
    return {
        "family": "moving, seeded",
        "N": N,
        "M": M,
        "instances": checked,
        "steps": steps,
        "exact": exact,
        "native_ms": (_ms(times, 50), _ms(times, 99)),
        "native_cpu_ms": (_ms(cpus, 50), _ms(cpus, 99)),
        "piqp_ms": (None, None),
        "piqp_cpu_ms": (None, None),
        "gurobi": empty,
        "scip": empty,
    }


def _cell(pair):
    return "-" if pair[0] is None else f"{pair[0]:.3g}/{pair[1]:.3g}"


def _anchor(a):
    if "note" in a:
        return a["note"]
    total, own = (a["build_solve_ms"], a["build_solve_p99_ms"]), (a["runtime_ms"], a["runtime_p99_ms"])
    return f"{_cell(total)} ({_cell(own)} own, n={a['n']})"


def table(rows: list) -> str:
    head = [
        "family",
        "size",
        "native med/p99 ms (CPU)",
        "piqp med/p99 ms (CPU)",
        "gurobi build+solve med/p99 (own m.Runtime) ms",
    ]
    head += ["scip build+solve (solve) ms", "exact"]
    body = [
        [
            r["family"],
            f"{r['N']}x{r['M']}",
            f"{_cell(r['native_ms'])} ({_cell(r['native_cpu_ms'])})",
            f"{_cell(r['piqp_ms'])} ({_cell(r['piqp_cpu_ms'])})",
            _anchor(r["gurobi"]),
            _anchor(r["scip"]),
            f"{r['exact']}/{r['instances']}",
        ]
        for r in rows
    ]
    widths = [max(len(x[c]) for x in body + [head]) for c in range(len(head))]
    return "\n".join(" | ".join(x.ljust(w) for x, w in zip(line, widths)) for line in [head] + body)


def targets(rows: list) -> list[tuple[str, str, str]]:
    """(verdict, target, value) for every target of issue 21 this benchmark measures."""
    out = []
    bad = [f"{r['family']} {r['N']}x{r['M']}" for r in rows if r["exact"] < r["instances"]]
    out.append(("PASS" if not bad else "MISS", "exact on every instance", "all" if not bad else ", ".join(bad)))
    for r in rows:
        size, label = (r["N"], r["M"]), f"{r['family']} {r['N']}x{r['M']}"
        med, p99 = r["native_ms"]
        cpu = r["native_cpu_ms"][0]
        if (r["family"] == "wide" or size == (1000, 20)) and size in TARGET_MEDIAN_MS and med is not None:
            need = TARGET_MEDIAN_MS[size]
            out.append(
                ("PASS" if med <= need else "MISS", f"median <= {need:g} ms, {label}", f"{med:.3g} ms (CPU {cpu:.3g})")
            )
        if size in TARGET_P99_MS and p99 is not None:
            need = TARGET_P99_MS[size]
            out.append(("PASS" if p99 <= need else "MISS", f"p99 <= {need:g} ms, {label}", f"{p99:.3g} ms"))
        alt = r["piqp_ms"][0]
        if med is not None and alt is not None:
            out.append(
                ("PASS" if med <= alt else "MISS", f"native no slower than piqp, {label}", f"{med:.3g} vs {alt:.3g}")
            )
        g = r["gurobi"]
        if size == (10, 5) and "runtime_ms" in g and med:
            ratio = g["runtime_ms"] / med
            out.append(
                (
                    "PASS" if ratio >= GUROBI_RATIO else "MISS",
                    f">= {GUROBI_RATIO:g}x Gurobi's own runtime, {label}",
                    f"{ratio:.3g}x: Gurobi's m.Runtime median (model built, one environment) / our median; "
                    f"build+solve {g['build_solve_ms'] / med:.3g}x",
                )
            )
        c = r["scip"]
        if "runtime_ms" in c and med:
            out.append(("info", f"SCIP's solve / ours, {label}", f"{c['runtime_ms'] / med:.3g}x (n={c['n']})"))
    return out


def run(
    n_instances: int = 30,
    seed: int = 0,
    families=tuple(FAMILIES),
    sizes=SIZES,
    moving_steps: int = MOVING_STEPS,
    log=print,
) -> list:
    avail = anchors.available()
    use = {"gurobi": avail["gurobi"], "scip": avail["scip"]}
    miqp.warm_up()
    warm = random_problem(np.random.default_rng(seed), 4, 3)
    miqp.solve(warm, engine="piqp")
    if use["gurobi"]:
        anchors.solve_gurobi(warm)
    rows = []
    seeds = np.random.SeedSequence(seed).spawn(len(families) * len(sizes))
    for k, (fam, (N, M)) in enumerate((f, s) for f in families for s in sizes):
        n = min(n_instances, INSTANCES.get((N, M), n_instances))
        rows.append(bench_family(fam, N, M, n, np.random.default_rng(seeds[k]), use))
        log(f"  {fam} {N}x{M}: native {_cell(rows[-1]['native_ms'])} ms, exact {rows[-1]['exact']}/{n}")
    if moving_steps:
        rows.append(bench_moving(*MOVING, moving_steps, np.random.default_rng(seeds[-1].spawn(1)[0])))
        log(f"  moving {MOVING[0]}x{MOVING[1]}: seeded {_cell(rows[-1]['native_ms'])} ms per step")
    return rows


def main(args) -> int:
    n = getattr(args, "instances", None) or (5 if getattr(args, "quick", False) else 30)
    load = os.getloadavg()
    print(f"mrta bench solver --families: {n} instances per family and size, load {load[0]:.2f}", flush=True)
    steps = QUICK_MOVING_STEPS if getattr(args, "quick", False) else MOVING_STEPS
    rows = run(n, int(getattr(args, "seed", 0) or 0), moving_steps=steps, log=lambda s: print(s, flush=True))
    print()
    print(table(rows))
    print("\ntargets (printed, not enforced):")
    for verdict, target, value in targets(rows):
        print(f"  [{verdict}] {target}: {value}")
    return 0 if all(r["exact"] == r["instances"] for r in rows) else 1
