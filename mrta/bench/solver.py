"""`mrta bench solver`: the exact MIQP solver against enumeration, Gurobi and SCIP.

Every solver gets the same paper-like instances (mrta.allocator.random_instances), one after the other, then a
sequence of steps of a slowly moving team seeded with the previous allocation, as the allocator runs.
Each instance is solved once after one untimed warm-up per solver (p99 is then a real per-step
latency); anchor times are around optimize() only. Every answer is rounded to an allocation and
re-evaluated exactly; an anchor worse than our optimum is the anchor's error (mrta.bench.anchors), and
our objective above any re-evaluated answer, above enumeration or (N <= 20) off the whole-team QP of our
allocation is our bug: printed loudly, exit status 1. Definitions: docs/performance.md sec. 8.
"""

from __future__ import annotations

import json
import os
import platform
import time

import numpy as np

from mrta.allocator import miqp
from mrta.allocator.enumerate import fixed_alpha_qp, solve_by_enumeration
from mrta.allocator.problem import Problem, distribution_cost, eligible_counts, switch_cost_of
from mrta.allocator.random_instances import ARENA_HIGH, ARENA_LOW, random_problem, random_team, team_problem
from mrta.allocator.robot_qp import solve_robot_qp
from mrta.bench import anchors

SIZES = [(4, 4), (10, 5), (20, 5), (50, 5), (100, 10)]
DEFAULT_INSTANCES = 30
QUICK_INSTANCES = 5
SEQUENCE_STEPS = 300
QUICK_SEQUENCE_STEPS = 30
SEQUENCE_TEAMS = [(10, 5), (4, 4)]
ENUM_LIMIT = 300  # enumerate where M^N <= this
REL_TOL = 1e-6  # "exact": within 1e-6 relative of our optimum...
# ...but never finer than what the QPs themselves resolve: PIQP runs at eps_abs 1e-9,
# which on objectives of ~1e-3 (a distribution met exactly) leaves ~1e-9 of noise.
ABS_FLOOR = 1e-8
TEAM_QP_MAX_N = 20  # independent whole-team QP check of our allocation up to this N
ANCHOR_TIME_LIMIT = 60.0
# SCIP takes seconds per instance (and hits the time limit from 20x5 on), so
# it gets the first few instances of each size and a wall-time budget per size.
SCIP_CAP = {(4, 4): 10, (10, 5): 5}
SCIP_CAP_DEFAULT = 3
SCIP_BUDGET_S = 60.0  # no new SCIP instance at a size once its SCIP time reaches this
GUROBI_BUDGET_S = 150.0
ANCHOR_EVERY = 10  # sequence: Gurobi (and enumeration) on every 10th step
SCIP_EVERY = 50  # sequence: SCIP on every 50th step

TARGETS = {
    "exact": "exact on every instance, every size (no solver finds a better allocation; "
    "enumeration and the whole-team QP agree)",
    "median_10x5_ms": 1.0,  # issue 12
    "median_100x10_ms": 20.0,  # issue 12
    "gurobi_ratio_min": 30.0,  # issue 12: at 10x5 (Gurobi's pip licence refuses larger models)
    "scip_ratio_min": 100.0,
}
# Quick runs: the target sizes, few instances; SCIP (seconds per instance, 20 s limit from
# 20x5 on) on a couple of the small ones only.
QUICK_SIZES = [(4, 4), (10, 5), (20, 5), (100, 10)]
QUICK_SCIP_CAP = {(4, 4): 2, (10, 5): 2, (20, 5): 1, (100, 10): 0}
ENGINE_TOL = 1e-8  # the two QP engines agree to this, relative to max(1, |objective|)


# ---------------------------------------------------------------- helpers


def _worse(a: float, b: float) -> bool:
    """a exceeds b by more than REL_TOL relative (inf counts as worse)."""
    if not np.isfinite(a):
        return np.isfinite(b)
    return a > b + max(REL_TOL * abs(b), ABS_FLOOR)


class ExactEvaluator:
    """Exact objective of a rounded allocation via per-robot QPs, cached per (robot, task)."""

    def __init__(self, problem: Problem):
        self.problem = problem
        self.cost = {}

    def __call__(self, top) -> float:
        pr = self.problem
        if top is None or len(top) != pr.n_robots or np.any(np.asarray(top) < 0):
            return float("inf")
        total = 0.0
        for i, m in enumerate(top):
            key = (i, int(m))
            if key not in self.cost:
                res = solve_robot_qp(pr.Lg[i], pr.r[i], pr.s[i], pr.u_max[i], int(m), pr.params)
                self.cost[key] = res.cost
            total += self.cost[key]
        if not np.isfinite(total):
            return float("inf")
        top = np.asarray(top)
        return total + distribution_cost(eligible_counts(top, pr), pr) + switch_cost_of(top, pr)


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


class Ledger:
    """Our-bug reports, collected across the whole run."""

    def __init__(self, log):
        self.log = log
        self.bugs = []

    def bug(self, where: str, msg: str):
        self.bugs.append({"where": where, "message": msg})
        self.log(f"!!! OUR BUG [{where}]: {msg}")


# ---------------------------------------------------------------- one instance


def _run_ours(problem, seed_top=None, engine=None):
    c0, t0 = time.process_time(), time.perf_counter()
    sol = (
        miqp.solve(problem, seed_top=seed_top)
        if engine is None
        else miqp.solve(problem, seed_top=seed_top, engine=engine)
    )
    dt, cpu = time.perf_counter() - t0, time.process_time() - c0
    return sol, {
        "time_s": dt,
        "cpu_s": cpu,
        "status": sol.status,
        "objective": float(sol.objective),
        "top": [int(m) for m in sol.top],
        "qp_solves": int(sol.stats.get("qp_solves", 0)),
        "rounds": int(sol.stats.get("rounds", 0)),
    }


def _check_ours(problem, sol, ev: ExactEvaluator, ledger: Ledger, where: str, team_check: bool = True) -> float:
    """Our objective, cross-checked against the per-robot re-evaluation and (small N) the whole-team QP."""
    if sol.status != "optimal":
        return float("inf")
    mine = ev(sol.top)
    if abs(mine - sol.objective) > max(REL_TOL * abs(mine), ABS_FLOOR):
        ledger.bug(where, f"our objective {sol.objective!r} != per-robot re-evaluation {mine!r}")
    if team_check and problem.n_robots <= TEAM_QP_MAX_N:
        res = fixed_alpha_qp(problem, tuple(int(m) for m in sol.top))
        team = float("inf") if res is None else res[0]
        if abs(team - sol.objective) > max(REL_TOL * abs(team), ABS_FLOOR):
            ledger.bug(where, f"our objective {sol.objective!r} != whole-team QP of our allocation {team!r}")
    return float(sol.objective)


def _check_engines(sol, alt, ledger: Ledger, where: str) -> None:
    """The native and the PIQP engine must give the same status and objective (ENGINE_TOL)."""
    if sol.status != alt.status:
        ledger.bug(where, f"engines disagree: native {sol.status}, piqp {alt.status}")
    elif sol.status == "optimal" and abs(sol.objective - alt.objective) > ENGINE_TOL * max(1.0, abs(alt.objective)):
        ledger.bug(where, f"engines disagree: native {sol.objective!r}, piqp {alt.objective!r}")


def _judge_anchor(res: anchors.AnchorResult, ours_obj: float, ev: ExactEvaluator, ledger: Ledger, where: str) -> dict:
    rec = {
        "status": res.status,
        "time_s": res.solve_time_s,
        "build_s": res.build_time_s,
        "objective_reported": res.objective,
        "alpha_frac": res.alpha_frac,
        "top": None if res.top is None else [int(m) for m in res.top],
        "info": {k: v for k, v in res.info.items() if k != "message"},
    }
    if "message" in res.info:
        rec["message"] = res.info["message"]
    exact = ev(res.top) if res.has_solution else float("inf")
    rec["objective_exact"] = exact
    rec["error"] = False
    rec["claims_optimal"] = res.status in ("optimal", "infeasible")
    if res.status == "optimal":
        rec["error"] = _worse(exact, ours_obj)
        rec["reported_below_optimum"] = bool(np.isfinite(ours_obj) and _worse(ours_obj, res.objective))
        rec["underreport_rel"] = (
            float((ours_obj - res.objective) / max(abs(ours_obj), 1e-12)) if np.isfinite(ours_obj) else None
        )
    elif res.status == "infeasible":
        rec["error"] = bool(np.isfinite(ours_obj))
    elif res.status == "time_limit":
        rec["incumbent_worse"] = _worse(exact, ours_obj)
    if res.has_solution and _worse(ours_obj, exact):
        ledger.bug(where, f"{res.solver} allocation {rec['top']} has exact objective {exact!r} < ours {ours_obj!r}")
    return rec


# ---------------------------------------------------------------- sizes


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


# ---------------------------------------------------------------- report


def _ratio_str(a):
    if not a or a.get("ratio_of_medians") is None:
        return "n/a"
    return (">=" if a.get("ratio_is_lower_bound") else "") + f"{a['ratio_of_medians']:.3g}x"


def _err_str(summary, use):
    parts = []
    for name, tag in (("gurobi", "G"), ("scip", "S")):
        if use[name] and summary[name]["tried"]:
            a = summary[name]
            parts.append(f"{tag} {a['errors']}/{a['claimed']}")
    if summary.get("enum") is not None:
        parts.append(f"E {summary['enum_errors']}/{summary['enum']['n']}")
    return " ".join(parts) or "-"


def _anchor_cell(summary, name, use):
    if not use[name]:
        return "not inst."
    a = summary[name]
    if a["tried"] == 0:
        return "-"
    if a["times"]["n"] == 0:
        return "size limit" if a["size_limit"] else "/".join(a["other"]) or "-"
    cell = _fmt_ms(a["times"])
    if a["time_limit"]:
        cell += f" ({a['time_limit']} TL)"
    return cell


def _row_notes(summary, use, time_limit):
    notes = list(summary["notes"])
    for name in ("gurobi", "scip"):
        if not use[name]:
            continue
        a = summary[name]
        if a["reported_below_optimum"]:
            notes.append(
                f"{name}: own objective below the exact optimum on {a['reported_below_optimum']} "
                f"of {a['optimal']} (by up to {a['max_underreport_rel']:.1e} rel.; "
                f"max |alpha - round(alpha)| {a['max_alpha_frac']:.1e})"
            )
        if a["time_limit"]:
            notes.append(
                f"{name}: {a['time_limit']} hit the {time_limit:g} s limit "
                f"({a['time_limit_incumbent_worse']} with a worse incumbent)"
            )
        if a["other"]:
            notes.append(f"{name}: {', '.join(a['other'])}")
    wall, cpu = summary["ours"].get("median_s"), summary.get("ours_cpu", {}).get("median_s")
    if wall and cpu and wall > 1.3 * cpu:
        notes.append(
            f"contended: our median wall {1e3 * wall:.3g} ms vs CPU {1e3 * cpu:.3g} ms "
            f"(load {summary['loadavg_end'][0]:.2f})"
        )
    if summary["ours_status"] != ["optimal"]:
        notes.append(f"ours status {summary['ours_status']}")
    return notes


def _table(summaries, use, time_limit):
    head = [
        "size",
        "ours med/p99 ms",
        "ours CPU med ms",
        "QP solves med",
        "enum med ms",
        "gurobi med/p99 ms",
        "scip med/p99 ms",
        "gurobi/ours",
        "scip/ours",
        "anchor errors",
        "notes",
    ]
    rows = []
    for sm in summaries:
        notes = _row_notes(sm, use, time_limit)
        rows.append(
            [
                f"{sm['size']} (n={sm['instances']})",
                _fmt_ms(sm["ours"]),
                _fmt_ms(sm.get("ours_cpu"), p99=False),
                f"{sm['qp_solves_median']:.0f} of {sm['pairs']}",
                _fmt_ms(sm["enum"], p99=False) if sm.get("enum") else "-",
                _anchor_cell(sm, "gurobi", use),
                _anchor_cell(sm, "scip", use),
                _ratio_str(sm.get("gurobi")) if use["gurobi"] else "-",
                _ratio_str(sm.get("scip")) if use["scip"] else "-",
                _err_str(sm, use),
                notes[0] if notes else "",
            ]
        )
        for extra in notes[1:]:
            rows.append([""] * (len(head) - 1) + [extra])
    widths = [max(len(str(r[c])) for r in rows + [head]) for c in range(len(head) - 1)]
    lines = [" | ".join(str(h).ljust(w) for h, w in zip(head, widths)) + " | " + head[-1]]
    lines.append("-+-".join("-" * w for w in widths) + "-+-" + "-" * 5)
    for r in rows:
        lines.append(" | ".join(str(x).ljust(w) for x, w in zip(r, widths)) + " | " + r[-1])
    return "\n".join(lines)


def _targets(summaries, bugs, use):
    by = {sm["size"]: sm for sm in summaries if not sm.get("sequence")}
    res = []

    def med_ms(label):
        sm = by.get(label)
        return None if sm is None or sm["ours"]["n"] == 0 else 1e3 * sm["ours"]["median_s"]

    res.append(
        {
            "target": "exact on every instance, every size",
            "value": f"{len(bugs)} our-bug reports",
            "verdict": "PASS" if not bugs else "MISS",
        }
    )
    for label, key in (("10x5", "median_10x5_ms"), ("100x10", "median_100x10_ms")):
        v = med_ms(label)
        sm = by.get(label)
        cpu = (
            ""
            if v is None or not sm.get("ours_cpu", {}).get("n")
            else f" (CPU {1e3 * sm['ours_cpu']['median_s']:.3g} ms, load {sm['loadavg_end'][0]:.2f})"
        )
        res.append(
            {
                "target": f"median <= {TARGETS[key]:g} ms at {label}",
                "value": "not measured" if v is None else f"{v:.3g} ms{cpu}",
                "verdict": "n/a" if v is None else ("PASS" if v <= TARGETS[key] else "MISS"),
            }
        )
    for name, key in (("gurobi", "gurobi_ratio_min"), ("scip", "scip_ratio_min")):
        need = TARGETS[key]
        parts, verdicts = [], []
        for label, sm in by.items():
            if sm["N"] * sm["M"] < 50:  # "10x5 and above"
                continue
            a = sm.get(name)
            if not use[name]:
                parts.append(f"{label} not installed")
                continue
            if a is None or a.get("ratio_of_medians") is None:
                why = "size limit" if a and a["size_limit"] else "no answer"
                parts.append(f"{label} n/a ({why})")
                continue
            ok = a["ratio_of_medians"] >= need
            verdicts.append(ok)
            parts.append(f"{label} {_ratio_str(a)}")
        verdict = "n/a" if not verdicts else ("PASS" if all(verdicts) else "MISS")
        res.append(
            {
                "target": f">= {need:g}x faster than {name} at 10x5 and above",
                "value": ", ".join(parts),
                "verdict": verdict,
            }
        )
    parts = []
    for label, sm in by.items():
        nat, alt = sm["ours"], sm.get("piqp_engine")
        if alt and alt["n"] and nat["n"]:
            parts.append(
                f"{label} {1e3 * alt['median_s']:.3g} vs {1e3 * nat['median_s']:.3g} ms "
                f"({alt['median_s'] / nat['median_s']:.3g}x)"
            )
    res.append(
        {
            "target": "engines: PIQP-engine vs native-engine median, same instances, same answers",
            "value": ", ".join(parts) or "not measured",
            "verdict": "info",
        }
    )
    return res


# ---------------------------------------------------------------- entry points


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


def report(result: dict) -> str:
    use = result["use"]
    cfg = result["config"]
    lines = [_table(result["summaries"], use, cfg["anchor_time_limit_s"]), ""]
    lines.append(
        "anchor errors: G/S/E = Gurobi/SCIP/enumeration answers claimed optimal whose rounded "
        f"allocation is worse than our optimum by > {REL_TOL:g} relative (exact per-robot QPs), "
        "out of those claimed optimal."
    )
    lines.append(
        "Times: single runs after a warm-up (perf_counter); anchors around optimize() only "
        f"(model build: Gurobi median {_build(result, 'gurobi')}, SCIP median {_build(result, 'scip')}); "
        "Gurobi Threads=1, SCIP sequential, default tolerances, "
        f"{cfg['anchor_time_limit_s']:g} s limit per instance ('TL': hit; its ratio is a lower bound). "
        f"SCIP only on the first {_caps(cfg)} instances per size and while that size's SCIP time "
        f"is below {cfg['scip_budget_s']:g} s; in the sequences Gurobi/enumeration on every "
        f"{cfg['anchor_every']}th step, SCIP every {cfg['scip_every']}th. "
        "Ratios: median anchor time / our median time on the same instances."
    )
    for line in result["anchors"]["skipped"]:
        lines.append(f"note: {line}")
    lines.append("")
    lines.append("targets (printed, not enforced):")
    for t in result["targets"]:
        lines.append(f"  [{t['verdict']:4}] {t['target']}: {t['value']}")
    if result["our_bugs"]:
        lines.append("")
        lines.append(
            f"!!! {len(result['our_bugs'])} OUR-BUG REPORT(S): our solver was beaten or disagreed "
            "with an exact re-evaluation:"
        )
        for b in result["our_bugs"][:20]:
            lines.append(f"!!!   [{b['where']}] {b['message']}")
    lines.append(
        f"total {result['elapsed_s']:.0f} s; load average at start {result['machine']['loadavg_start']}, "
        f"at end {result['machine'].get('loadavg_end')} ({result['machine']['cpus']} CPUs)"
    )
    return "\n".join(lines)


def _caps(cfg):
    cap = cfg["scip_cap"]
    if isinstance(cap, dict):
        return ", ".join([f"{k}: {v}" for k, v in cap.items()] + [f"else {cfg['scip_cap_default']}"])
    return str(cap)


def _build(result, name):
    vals = [sm[name]["build"] for sm in result["summaries"] if name in sm and sm[name]["build"]["n"]]
    if not vals:
        return "-"
    return f"{1e3 * float(np.median([v['median_s'] for v in vals])):.3g} ms"


def _jsonable(obj):
    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, (np.floating, float)):
        return float(obj) if np.isfinite(obj) else None
    if isinstance(obj, (np.integer,)):
        return int(obj)
    if isinstance(obj, np.bool_):
        return bool(obj)
    if isinstance(obj, np.ndarray):
        return _jsonable(obj.tolist())
    return obj


def main(args) -> int:
    """`mrta bench solver [--quick] [--instances N] [--seed S] [--json FILE]` (--families: mrta.bench.families)."""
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
    return 1 if result["our_bugs"] else 0
