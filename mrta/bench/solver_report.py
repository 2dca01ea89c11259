"""`mrta bench solver`'s report: the table per size, the targets as PASS/MISS (printed, never enforced)."""

from __future__ import annotations

import numpy as np

from mrta.bench.solver_checks import REL_TOL
from mrta.bench.solver_runs import _fmt_ms

TARGETS = {
    "exact": "exact on every instance, every size (no solver finds a better allocation; "
    "enumeration and the whole-team QP agree)",
    "median_10x5_ms": 1.0,  # issue 12
    "median_100x10_ms": 20.0,  # issue 12
    "gurobi_ratio_min": 30.0,  # issue 12: at 10x5 (Gurobi's pip licence refuses larger models)
    "scip_ratio_min": 100.0,
}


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
