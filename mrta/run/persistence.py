"""The persistence figures of a run with batteries (docs/method.md sec. 13): charges and task coverage.

From a trace with the charge column: per robot the least charge (J) and how many times it went to
charge; per task the steps at which its energy (the least V among the robots holding it) is above a
threshold after its first approach (the first step it is below it: the robots drive there from their starts),
split into steps while a robot that last worked on it charges (or returns from a charge, until it holds a work
task again) and the others. The target of `persistent.toml`: no charge reaches 0, and no task above its
threshold at any other step.
"""

from __future__ import annotations

import numpy as np

THRESHOLD = 0.0625  # m^2: a robot within 0.25 m of the goal


def persistence(data: dict, work: list[str], stations: list[str], threshold: float = THRESHOLD) -> dict:
    """{"robots": {id: {"min_charge", "charges"}}, "tasks": {id: {"above_excused", "above", "approached"}},
    "target"}: a task never approached misses the target."""
    robots = sorted(set(data["robot"].tolist()))
    steps, first = np.unique(data["step"], return_index=True)
    out: dict = {"robots": {}, "tasks": {t: {"above_excused": 0, "above": 0} for t in work}}
    approached = {t: False for t in work}
    last_work = {r: "" for r in robots}
    away = {r: False for r in robots}  # charging, or back from it and not yet on a work task
    for rid in robots:
        mask = data["robot"] == rid
        task = data["task"][mask]
        going = (np.isin(task[1:], stations) & ~np.isin(task[:-1], stations)).sum() + int(task[0] in stations)
        out["robots"][rid] = {"min_charge": float(np.nanmin(data["charge"][mask])), "charges": int(going)}
    order = np.argsort(data["step"], kind="stable")
    rows: dict[int, list[int]] = {k: [] for k in steps.tolist()}
    for j in order.tolist():
        rows[int(data["step"][j])].append(j)
    for k in steps.tolist():
        idx = rows[k]
        for j in idx:
            rid, tid = data["robot"][j], data["task"][j]
            if tid in stations:
                away[rid] = True
            elif tid:
                if not away[rid] or data["energy"][j] <= threshold:
                    away[rid] = False
                last_work[rid] = tid if not away[rid] else last_work[rid]
        for t in work:
            held = [data["energy"][j] for j in idx if data["task"][j] == t]
            if (min(held) if held else np.inf) <= threshold:
                approached[t] = True
                continue
            if not approached[t]:
                continue  # the first approach
            excused = any(away[r] and last_work[r] == t for r in robots)
            out["tasks"][t]["above_excused" if excused else "above"] += 1
    least = min(v["min_charge"] for v in out["robots"].values())
    for t in work:
        out["tasks"][t]["approached"] = approached[t]
    out["target"] = bool(least > 0 and all(v["above"] == 0 and v["approached"] for v in out["tasks"].values()))
    return out


def persistence_line(mode: str, figures: dict) -> str:
    """One line of `mrta run`'s output: the least charge per robot, the tasks' steps above, PASS or MISS."""
    charges = ", ".join(f"{r} {v['min_charge']:.1f} J" for r, v in figures["robots"].items())
    above = ", ".join(f"{t} {v['above']}" for t, v in figures["tasks"].items())
    verdict = "PASS" if figures["target"] else "MISS"
    return f"{mode}: least charge {charges}; steps above the task threshold otherwise: {above} -> {verdict}"
