"""`mrta bench run`: how fast the embedded loop runs, and where its time goes.

Runs a scenario (default exp1) in both modes exactly as `mrta run` does
(trace, plots and the Rerun recording included), and prints the real-time
factor with the time of each part per step, plus the GP prediction time for
the whole team per step. Figures, not assertions: the machine is shared.
"""
from __future__ import annotations

import json
import os
import tempfile
import time
from pathlib import Path

import numpy as np


def main(args) -> int:
    from mrta.run.outputs import write_run
    from mrta.run.embedded import disturbance_models, run_embedded
    from mrta.config import load_scenario

    scenario = load_scenario(getattr(args, "scenario", None) or "exp1")
    if args.quick:
        from dataclasses import replace

        scenario = replace(scenario, duration=min(scenario.duration, 20.0))
    out = Path(tempfile.mkdtemp(prefix="mrta-bench-run-"))
    figures = {"scenario": scenario.name, "steps": scenario.steps, "load_avg_start": os.getloadavg()}
    models = disturbance_models(scenario, args.seed)  # trained (or loaded) once, outside the timing
    print(f"{scenario.name}: {scenario.steps} steps of {scenario.dt} s ({scenario.duration:.0f} s simulated)")
    header = f"{'mode':<9} {'x real time':>11} {'loop ms/step':>12} {'outputs s':>9}   per step (ms): " \
             "miqp | rows+update | safety | gp | world | trace"
    print(header)
    for mode in ("robust", "baseline"):
        t0 = time.perf_counter()
        result = run_embedded(scenario, mode, args.seed, models=models if mode == "robust" else None)
        loop = time.perf_counter() - t0
        t1 = time.perf_counter()
        write_run(result, out / mode, loop)
        outputs = time.perf_counter() - t1
        total = loop + outputs
        per = {k: 1e3 * v / scenario.steps for k, v in result.timing.items() if k != "learner_setup"}
        factor = scenario.duration / total
        figures[mode] = {"realtime_factor_with_outputs": factor, "loop_s": loop, "outputs_s": outputs,
                         "per_step_ms": per, "miqp_median_ms": float(np.median(result.solve_times) * 1e3)}
        print(f"{mode:<9} {factor:>10.1f}x {1e3 * loop / scenario.steps:>12.2f} {outputs:>9.2f}   "
              f"{per['miqp']:.2f} | {per['rows_and_update']:.2f} | {per['safety_filter']:.2f} | "
              f"{per['gp_predict']:.2f} | {per['world']:.2f} | {per['trace']:.2f}")
    # GP prediction for the whole team at one step (the 1 ms target)
    states = scenario.initial_states()
    ids = scenario.robot_ids
    reps = []
    for _ in range(200):
        t = time.perf_counter()
        for rid, x in zip(ids, states):
            models[rid].psi(x)
        reps.append(time.perf_counter() - t)
    gp_ms = float(np.median(reps) * 1e3)
    figures["gp_team_predict_ms_median"] = gp_ms
    figures["load_avg_end"] = os.getloadavg()
    print(f"GP prediction, whole team ({len(ids)} robots), per step: median {gp_ms:.3f} ms (target <= 1 ms)")
    target = figures["robust"]["realtime_factor_with_outputs"], figures["baseline"]["realtime_factor_with_outputs"]
    print(f"target >= 20x real time: robust {target[0]:.1f}x, baseline {target[1]:.1f}x -> "
          f"{'PASS' if min(target) >= 20 else 'MISS'}; load average {figures['load_avg_start']} -> "
          f"{figures['load_avg_end']}")
    if args.json:
        Path(args.json).write_text(json.dumps(figures, indent=2))
    return 0
