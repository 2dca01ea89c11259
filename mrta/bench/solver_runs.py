"""`mrta bench solver`'s runs: the instances of one size, and a moving team's sequence of steps.

Every solver gets the same instances, one after the other; each is solved once after the run's warm-up
(p99 is then a real per-step latency); anchors are timed around optimize() only and judged by
`solver_checks`. A sequence seeds every step with the previous allocation, as the allocator runs.
"""

from __future__ import annotations

import os
import time

import numpy as np

from mrta.allocator.enumerate import solve_by_enumeration
from mrta.allocator.random_instances import ARENA_HIGH, ARENA_LOW, random_problem, random_team, team_problem
from mrta.bench import anchors
from mrta.bench.solver_checks import ExactEvaluator, _check_engines, _check_ours, _judge_anchor, _run_ours, _worse

ENUM_LIMIT = 300  # enumerate where M^N <= this
GUROBI_BUDGET_S = 150.0


def _ms(x):
    return None if x is None or not np.isfinite(x) else 1e3 * x


def _stats(times):
    t = np.asarray([x for x in times if x is not None and np.isfinite(x)], dtype=float)
    if t.size == 0:
        return {"n": 0, "median_s": None, "p99_s": None, "max_s": None}
    return {
        "n": int(t.size),
        "median_s": float(np.median(t)),
        "p99_s": float(np.percentile(t, 99)),
        "max_s": float(t.max()),
    }


def _fmt_ms(st, p99=True):
    if not st or st.get("n", 0) == 0:
        return "-"
    med = 1e3 * st["median_s"]
    if not p99:
        return f"{med:.3g}"
    return f"{med:.3g}/{1e3 * st['p99_s']:.3g}"


def _anchor_summary(recs, ours_times):
    """Times, errors and the ratio of medians over the instances the anchor answered."""
    timed = [
        (r["time_s"], t)
        for r, t in zip(recs, ours_times)
        if r is not None and r["status"] in ("optimal", "time_limit", "infeasible")
    ]
    out = {
        "tried": sum(r is not None for r in recs),
        "optimal": sum(r is not None and r["status"] == "optimal" for r in recs),
        "time_limit": sum(r is not None and r["status"] == "time_limit" for r in recs),
        "size_limit": sum(r is not None and r["status"] == "size_limit" for r in recs),
        "other": sorted(
            {
                r["status"]
                for r in recs
                if r is not None and r["status"] not in ("optimal", "time_limit", "size_limit", "infeasible")
            }
        ),
        "errors": sum(r is not None and r["error"] for r in recs),
        "claimed": sum(r is not None and r["claims_optimal"] for r in recs),
        "reported_below_optimum": sum(r is not None and r.get("reported_below_optimum", False) for r in recs),
        "time_limit_incumbent_worse": sum(r is not None and r.get("incumbent_worse", False) for r in recs),
        "max_underreport_rel": max(
            [r["underreport_rel"] for r in recs if r is not None and r.get("underreport_rel") is not None], default=None
        ),
        "max_alpha_frac": max(
            [r["alpha_frac"] for r in recs if r is not None and np.isfinite(r["alpha_frac"])], default=None
        ),
        "build": _stats([r["build_s"] for r in recs if r is not None]),
        "times": _stats([a for a, _ in timed]),
    }
    if timed:
        a = np.array([x for x, _ in timed])
        o = np.array([y for _, y in timed])
        out["ratio_of_medians"] = float(np.median(a) / np.median(o))
        out["ratio_per_instance_min"] = float(np.min(a / o))
        out["ratio_per_instance_median"] = float(np.median(a / o))
        out["ratio_is_lower_bound"] = out["time_limit"] > 0
    else:
        out["ratio_of_medians"] = None
    return out


def _bench_size(N, M, n_instances, rng, use, time_limit, scip_cap, scip_budget, ledger, log):
    label = f"{N}x{M}"
    do_enum = M**N <= ENUM_LIMIT
    recs = []
    grb_spent = scip_spent = 0.0
    grb_refused = False
    notes = []
    for k in range(n_instances):
        problem = random_problem(rng, N, M)
        where = f"{label} #{k}"
        ev = ExactEvaluator(problem)
        sol, ours = _run_ours(problem)
        ours_obj = _check_ours(problem, sol, ev, ledger, where)
        alt, alt_rec = _run_ours(problem, engine="piqp")  # the design's PIQP engine, same instance
        _check_engines(sol, alt, ledger, where)
        rec = {"ours": ours, "piqp_engine": alt_rec, "enum": None, "gurobi": None, "scip": None}
        if do_enum:
            t0 = time.perf_counter()
            en = solve_by_enumeration(problem)
            rec["enum"] = {"time_s": time.perf_counter() - t0, "status": en.status, "objective": float(en.objective)}
            en_obj = en.objective if en.status == "optimal" else float("inf")
            if _worse(ours_obj, en_obj):
                ledger.bug(where, f"enumeration {en_obj!r} < ours {ours_obj!r}")
            rec["enum"]["error"] = _worse(en_obj, ours_obj)  # would be a bug in the reference
        if use["gurobi"] and not grb_refused and grb_spent < GUROBI_BUDGET_S:
            g = anchors.solve_gurobi(problem, time_limit=time_limit)
            rec["gurobi"] = _judge_anchor(g, ours_obj, ev, ledger, where)
            grb_spent += g.solve_time_s if np.isfinite(g.solve_time_s) else 0.0
            if g.status == "size_limit":
                grb_refused = True
                notes.append(
                    f"Gurobi refused: {g.info.get('message', '')} "
                    f"({g.info.get('vars')} vars, {g.info.get('constrs')} constrs); "
                    f"not retried on the other instances"
                )
        if use["scip"] and k < scip_cap and scip_spent < scip_budget:
            c = anchors.solve_scip(problem, time_limit=time_limit)
            rec["scip"] = _judge_anchor(c, ours_obj, ev, ledger, where)
            scip_spent += c.solve_time_s if np.isfinite(c.solve_time_s) else 0.0
        recs.append(rec)
    if use["gurobi"] and grb_spent >= GUROBI_BUDGET_S:
        notes.append(f"Gurobi budget {GUROBI_BUDGET_S:.0f} s reached")
    n_scip = sum(r["scip"] is not None for r in recs)
    if use["scip"] and n_scip < n_instances:
        notes.append(f"SCIP on the first {n_scip} of {n_instances} (cap {scip_cap}, budget {scip_budget:.0f} s)")
    summary = _summary(
        recs,
        label,
        N,
        M,
        n_instances,
        do_enum,
        use,
        notes,
        piqp_engine=_stats([r["piqp_engine"]["time_s"] for r in recs]),
        piqp_engine_cpu=_stats([r["piqp_engine"]["cpu_s"] for r in recs]),
    )
    log(
        f"  {label}: ours median {_fmt_ms(summary['ours'])} ms (PIQP engine {_fmt_ms(summary['piqp_engine'])} ms)"
        + "".join(
            f", {n} {_fmt_ms(summary[n]['times'])} ms ({summary[n]['tried']} tried)"
            for n in ("gurobi", "scip")
            if use[n]
        )
    )
    return summary, recs


def _summary(
    recs: list, label: str, N: int, M: int, instances: int, do_enum: bool, use: dict, notes: list, **extra
) -> dict:
    """One size's figures (ours, its CPU time, QP solves, enumeration, each anchor against ours), plus `extra`."""
    ours_times = [r["ours"]["time_s"] for r in recs]
    summary = {
        "size": label,
        "N": N,
        "M": M,
        "instances": instances,
        "ours": _stats(ours_times),
        "ours_cpu": _stats([r["ours"]["cpu_s"] for r in recs]),
        "loadavg_end": [round(x, 2) for x in os.getloadavg()],
        "ours_status": sorted({r["ours"]["status"] for r in recs}),
        "qp_solves_median": float(np.median([r["ours"]["qp_solves"] for r in recs])),
        "qp_solves_max": int(max(r["ours"]["qp_solves"] for r in recs)),
        "pairs": N * M,
        "enum": _stats([r["enum"]["time_s"] for r in recs if r["enum"]]) if do_enum else None,
        "enum_errors": sum(bool(r["enum"] and r["enum"]["error"]) for r in recs),
        "notes": notes,
        **extra,
    }
    for name in ("gurobi", "scip"):
        if use[name]:
            summary[name] = _anchor_summary([r[name] for r in recs], ours_times)
    return summary


# ---------------------------------------------------------------- sequence


def _step_team(rng, states, goals, top, step_size=0.01, pull=0.005):
    """Every robot: a ~1 cm random walk plus `pull` m toward its current task's goal."""
    out = states.copy()
    walk = rng.normal(scale=step_size / np.sqrt(2.0), size=(len(states), 2))
    for i in range(len(states)):
        if 0 <= top[i] < len(goals):
            d = goals[top[i]] - states[i, :2]
            n = np.linalg.norm(d)
            if n > 1e-9:
                walk[i] += min(pull, n) * d / n
    out[:, :2] = np.clip(out[:, :2] + walk, ARENA_LOW, ARENA_HIGH)
    out[:, 2] = np.angle(np.exp(1j * (out[:, 2] + rng.normal(scale=0.05, size=len(states)))))
    return out


def _bench_sequence(N, M, steps, rng, use, time_limit, anchor_every, scip_every, scip_budget, ledger, log):
    label = f"seq {N}x{M}"
    states, goals, s = random_team(rng, N, M)
    do_enum = M**N <= ENUM_LIMIT
    top = None
    recs = []
    changes = 0
    scip_spent = 0.0
    grb_refused = False
    for k in range(steps):
        problem = team_problem(states, goals, s)
        where = f"{label} step {k}"
        ev = ExactEvaluator(problem)
        sol, ours = _run_ours(problem, seed_top=top)
        cold, cold_rec = _run_ours(problem)
        ours_obj = _check_ours(problem, sol, ev, ledger, where, team_check=k % anchor_every == 0)
        cold_obj = float(cold.objective) if cold.status == "optimal" else float("inf")
        if _worse(ours_obj, cold_obj) or _worse(cold_obj, ours_obj):
            ledger.bug(where, f"seeded objective {ours_obj!r} != cold objective {cold_obj!r}")
        rec = {"ours": ours, "cold": cold_rec, "enum": None, "gurobi": None, "scip": None}
        if do_enum and k % anchor_every == 0:
            t0 = time.perf_counter()
            en = solve_by_enumeration(problem)
            en_obj = en.objective if en.status == "optimal" else float("inf")
            rec["enum"] = {
                "time_s": time.perf_counter() - t0,
                "objective": float(en.objective),
                "error": _worse(en_obj, ours_obj),
            }
            if _worse(ours_obj, en_obj):
                ledger.bug(where, f"enumeration {en_obj!r} < ours {ours_obj!r}")
        if use["gurobi"] and not grb_refused and k % anchor_every == 0:
            g = anchors.solve_gurobi(problem, time_limit=time_limit)
            rec["gurobi"] = _judge_anchor(g, ours_obj, ev, ledger, where)
            grb_refused = g.status == "size_limit"
        if use["scip"] and k % scip_every == 0 and scip_spent < scip_budget:
            c = anchors.solve_scip(problem, time_limit=time_limit)
            rec["scip"] = _judge_anchor(c, ours_obj, ev, ledger, where)
            scip_spent += c.solve_time_s if np.isfinite(c.solve_time_s) else 0.0
        if top is not None and sol.status == "optimal" and np.any(sol.top != top):
            changes += 1
        new_top = sol.top if sol.status == "optimal" else (top if top is not None else sol.top)
        top = np.asarray(new_top, dtype=int)
        states = _step_team(rng, states, goals, top)
        recs.append(rec)
    notes = [
        f"warm seed = previous step's allocation; {changes} re-allocations in {steps} steps; "
        f"cold (unseeded) median {_fmt_ms(_stats([r['cold']['time_s'] for r in recs]), p99=False)} ms; "
        f"anchors/enum on every {anchor_every}th step, SCIP every {scip_every}th"
    ]
    summary = _summary(
        recs,
        label,
        N,
        M,
        steps,
        do_enum,
        use,
        notes,
        sequence=True,
        ours_cold=_stats([r["cold"]["time_s"] for r in recs]),
        cold_qp_solves_median=float(np.median([r["cold"]["qp_solves"] for r in recs])),
        reallocations=changes,
    )
    log(f"  {label}: ours median {_fmt_ms(summary['ours'])} ms over {steps} steps")
    return summary, recs
