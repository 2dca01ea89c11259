"""`mrta bench solver`: the exact MIQP solver against enumeration, Gurobi and SCIP.

Every solver gets the same paper-like instances (mrta.allocator.random_instances), one after the other, then a
sequence of steps of a slowly moving team seeded with the previous allocation, as the allocator runs.
Each instance is solved once after one untimed warm-up per solver (p99 is then a real per-step
latency); anchor times are around optimize() only. Every answer is rounded to an allocation and
re-evaluated exactly; an anchor worse than our optimum is the anchor's error (mrta.bench.anchors), and
our objective above any re-evaluated answer, above enumeration or (N <= 20) off the whole-team QP of our
allocation is our bug: printed loudly, exit status 1. Then (not --quick) the instance families
(mrta.bench.families), and head counts, requirements, idles and charge rows (mrta.bench.needs). Definitions:
docs/performance.md sec. 8.
"""

from __future__ import annotations

import json
import os
import platform
import time
from types import SimpleNamespace
from typing import Any

import numpy as np

from mrta.allocator import miqp
from mrta.allocator.enumerate import solve_by_enumeration
from mrta.allocator.random_instances import random_problem
from mrta.bench import anchors
from mrta.bench.solver_checks import REL_TOL, ExactEvaluator, Ledger, _worse  # noqa: F401 - the bench's interface
from mrta.bench.solver_report import _jsonable, _targets, report
from mrta.bench.solver_runs import ENUM_LIMIT, GUROBI_BUDGET_S, _bench_sequence, _bench_size

SIZES = [(4, 4), (10, 5), (20, 5), (50, 5), (100, 10)]
DEFAULT_INSTANCES = 30
QUICK_INSTANCES = 5
SEQUENCE_STEPS = 300
QUICK_SEQUENCE_STEPS = 30
SEQUENCE_TEAMS = [(10, 5), (4, 4)]
ANCHOR_TIME_LIMIT = 60.0
# SCIP takes seconds per instance (and hits the time limit from 20x5 on), so
# it gets the first few instances of each size and a wall-time budget per size.
SCIP_CAP = {(4, 4): 10, (10, 5): 5}
SCIP_CAP_DEFAULT = 3
SCIP_BUDGET_S = 60.0  # no new SCIP instance at a size once its SCIP time reaches this
ANCHOR_EVERY = 10  # sequence: Gurobi (and enumeration) on every 10th step
SCIP_EVERY = 50  # sequence: SCIP on every 50th step

# Quick runs: the target sizes, few instances; SCIP (seconds per instance, 20 s limit from
# 20x5 on) on a couple of the small ones only.
QUICK_SIZES = [(4, 4), (10, 5), (20, 5), (100, 10)]
QUICK_SCIP_CAP = {(4, 4): 2, (10, 5): 2, (20, 5): 1, (100, 10): 0}


def run_benchmark(
    sizes=SIZES,
    n_instances=DEFAULT_INSTANCES,
    seed=0,
    sequence_steps=SEQUENCE_STEPS,
    sequence_teams=SEQUENCE_TEAMS,
    use_anchors=("gurobi", "scip"),
    time_limit=ANCHOR_TIME_LIMIT,
    scip_cap=None,
    scip_budget_s=SCIP_BUDGET_S,
    anchor_every=ANCHOR_EVERY,
    scip_every=SCIP_EVERY,
    log=print,
) -> dict:
    """Run everything and return all figures (JSON-serialisable). Prints progress through `log`."""
    t_start = time.perf_counter()
    avail = anchors.available()
    use = {name: (name in use_anchors and avail[name]) for name in ("gurobi", "scip")}
    skipped = [
        f"{name} not installed (or no licence): skipped"
        for name in ("gurobi", "scip")
        if name in use_anchors and not avail[name]
    ]
    for line in skipped:
        log(f"note: {line}")
    ledger = Ledger(log)
    ss = np.random.SeedSequence(seed)
    size_seeds = ss.spawn(len(sizes) + len(sequence_teams) + 1)

    first_solve_s = _warm_up(np.random.default_rng(size_seeds[-1]), use, time_limit, log)
    budget = (scip_budget_s, anchor_every, scip_every)  # _config's last three

    summaries, details = [], {}
    for (N, M), sd in zip(sizes, size_seeds):
        if isinstance(scip_cap, dict):
            cap = scip_cap.get((N, M), SCIP_CAP_DEFAULT)
        else:
            cap = scip_cap if scip_cap is not None else SCIP_CAP.get((N, M), SCIP_CAP_DEFAULT)
        sm, recs = _bench_size(
            N, M, n_instances, np.random.default_rng(sd), use, time_limit, cap, scip_budget_s, ledger, log
        )
        summaries.append(sm)
        details[sm["size"]] = recs
    if sequence_steps > 0:
        for (N, M), sd in zip(sequence_teams, size_seeds[len(sizes) :]):
            periods = (anchor_every, scip_every, scip_budget_s)
            sm, recs = _bench_sequence(
                N, M, sequence_steps, np.random.default_rng(sd), use, time_limit, *periods, ledger, log
            )
            summaries.append(sm)
            details[sm["size"]] = recs
    return {
        "config": _config(sizes, n_instances, seed, sequence_steps, sequence_teams, time_limit, scip_cap, *budget),
        "anchors": {"available": avail, "used": use, "skipped": skipped},
        "machine": {
            "cpus": os.cpu_count(),
            "loadavg_start": None,
            "python": platform.python_version(),
            "platform": platform.platform(),
        },
        "summaries": summaries,
        "targets": _targets(summaries, ledger.bugs, use),
        "our_bugs": ledger.bugs,
        "details": details,
        "elapsed_s": time.perf_counter() - t_start,
        "first_solve_s": first_solve_s,
        "use": use,
    }


def _warm_up(rng, use: dict, time_limit: float, log) -> float:
    """An untimed first call of every solver (imports, first-call set-up); the first MIQP solve's seconds."""
    warm = random_problem(rng, 3, 3)
    t0 = time.perf_counter()
    miqp.solve(warm)
    first_solve_s = time.perf_counter() - t0
    log(
        f"first solve {first_solve_s:.2f} s (the compiled kernels: numba compiles them when their source is "
        f"new to this install, a first run or an edit; later runs load its cache)"
    )
    solve_by_enumeration(warm)
    if use["gurobi"]:
        anchors.solve_gurobi(warm, time_limit=time_limit)
    if use["scip"]:
        anchors.solve_scip(warm, time_limit=time_limit)
    return first_solve_s


def _config(
    sizes,
    n_instances,
    seed,
    sequence_steps,
    sequence_teams,
    time_limit,
    scip_cap,
    scip_budget_s,
    anchor_every,
    scip_every,
) -> dict:
    """The benchmark's settings, as recorded with its figures."""
    return {
        "sizes": [f"{N}x{M}" for N, M in sizes],
        "instances": n_instances,
        "seed": seed,
        "sequence_steps": sequence_steps,
        "sequence_teams": [f"{N}x{M}" for N, M in sequence_teams],
        "anchor_time_limit_s": time_limit,
        "scip_cap": {f"{N}x{M}": c for (N, M), c in (scip_cap if isinstance(scip_cap, dict) else SCIP_CAP).items()}
        if not isinstance(scip_cap, int)
        else scip_cap,
        "scip_cap_default": SCIP_CAP_DEFAULT,
        "scip_budget_s": scip_budget_s,
        "gurobi_budget_s": GUROBI_BUDGET_S,
        "anchor_every": anchor_every,
        "scip_every": scip_every,
        "rel_tol": REL_TOL,
        "enum_limit": ENUM_LIMIT,
        "timing": "single runs after a warm-up, perf_counter around the call; anchors around optimize() only",
    }


def main(args) -> int:
    """`mrta bench solver [--quick] [--instances N] [--seed S] [--json FILE]`: the sizes and sequences here, then
    (not --quick) issue 21's families and targets (mrta.bench.families; --families: those alone), then issue 23's
    needs against enumeration and the anchors (mrta.bench.needs, as `mrta bench needs`)."""
    quick = bool(getattr(args, "quick", False))
    n = getattr(args, "instances", None) or (QUICK_INSTANCES if quick else DEFAULT_INSTANCES)
    seed = int(getattr(args, "seed", 0) or 0)
    load0 = os.getloadavg()
    kw = {}
    if quick:
        kw = {
            "sizes": QUICK_SIZES,
            "sequence_steps": QUICK_SEQUENCE_STEPS,
            "time_limit": 20.0,
            "scip_cap": QUICK_SCIP_CAP,
            "scip_budget_s": 20.0,
        }
    print(
        f"mrta bench solver: {'quick, ' if quick else ''}{n} instances per size, seed {seed}, "
        f"load average {load0[0]:.2f} {load0[1]:.2f} {load0[2]:.2f} on {os.cpu_count()} CPUs",
        flush=True,
    )
    result = run_benchmark(n_instances=n, seed=seed, log=lambda s: print(s, flush=True), **kw)
    result["machine"]["loadavg_start"] = [round(x, 2) for x in load0]
    result["machine"]["loadavg_end"] = [round(x, 2) for x in os.getloadavg()]
    print()
    print(report(result))
    if getattr(args, "json", None):
        with open(args.json, "w", encoding="utf-8") as fh:
            json.dump(_jsonable(result), fh, indent=1)
        print(f"figures written to {args.json}")
    rc = 1 if result["our_bugs"] else 0
    from mrta.bench import families, needs

    if not quick:
        print()
        rc = max(rc, families.main(args))
    print()  # head counts, requirements, idles and charge rows against enumeration, Gurobi and SCIP (issue 23)
    return max(rc, needs.main(needs_args(args)))


def needs_args(args) -> Any:
    """`mrta bench needs`'s arguments from the solver bench's: its own instance count, the same seed and quickness;
    no JSON file (the solver's figures are written there)."""
    return SimpleNamespace(
        instances=None, seed=getattr(args, "seed", 0), quick=getattr(args, "quick", False), json=None
    )
