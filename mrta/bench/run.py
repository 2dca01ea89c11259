"""`mrta bench run`: how fast the embedded loop runs, and where its time goes.

Runs exp1 in both modes, then the 24-, 100- and 1000-robot teams (baseline: no learner), as `mrta run`
does (outputs included), and prints each one's real-time factor (simulated time over the loop's wall
time, setup included: what `mrta run` prints), its steps-only factor and setup seconds, its CPU time,
the time of each part per step and the GP prediction time for the team per step. The compiled kernels
are compiled (or loaded) in a child process first, so every run measures their load, not their
compilation. Then the targets as PASS/MISS (exp1 >= 30x real time in both modes, 24 robots >= 10x,
100 robots >= 1x, team1000's >= 0.5x), figures next to the load average, never assertions.
--scenario NAME: that scenario alone (both modes); --quick: at most 20 s simulated each.
What each figure means, exactly: docs/performance.md sec. 7.
"""

from __future__ import annotations

import json
import os
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from mrta.run import kernels

# (scenario, modes, the real-time factor each mode must reach)
TARGETS = (
    ("exp1", ("robust", "baseline"), 30.0),
    ("team24", ("baseline",), 10.0),
    ("team100", ("baseline",), 1.0),
    ("team1000", ("baseline",), 0.5),  # issue 21
)


def _bench_scenario(scenario, modes, seed, out: Path) -> dict:
    """Run `scenario` in each mode (outputs written); figures per mode."""
    from mrta.run.embedded import disturbance_models, run_embedded
    from mrta.run.outputs import write_run

    figures = {"scenario": scenario.name, "robots": len(scenario.robot_ids), "steps": scenario.steps}
    models = disturbance_models(scenario, seed) if "robust" in modes else None  # outside the timing
    print(
        f"{scenario.name}: {len(scenario.robot_ids)} robots, {len(scenario.task_ids)} tasks, "
        f"{scenario.steps} steps of {scenario.dt} s ({scenario.duration:.0f} s simulated)"
    )
    print(
        f"  {'mode':<9} {'x real time':>11} {'(cpu)':>7} {'steps':>7} {'+outputs':>8} {'loop s':>6} {'setup s':>7} "
        f"{'cpu s':>6} {'outputs s':>9} {'ms/step':>7}   per step (ms): miqp | rows+update | safety | gp | world | "
        f"trace | other"
    )
    for mode in modes:
        ends = []  # perf_counter at the end of each step

        def on_step(k, t, out, ends=ends):
            ends.append(time.perf_counter())

        t0, c0 = time.perf_counter(), time.process_time()
        result = run_embedded(scenario, mode, seed, models=models if mode == "robust" else None, on_step=on_step)
        loop, loop_cpu = time.perf_counter() - t0, time.process_time() - c0
        steps_s = (ends[-1] - ends[0]) / max(1, len(ends) - 1)  # s per step after the first
        setup = loop - steps_s * scenario.steps
        t1, c1 = time.perf_counter(), time.process_time()
        write_run(result, out / scenario.name / mode, loop)
        outputs, outputs_cpu = time.perf_counter() - t1, time.process_time() - c1
        per = {k: 1e3 * v / scenario.steps for k, v in result.timing.items() if k != "learner_setup"}
        per["other"] = 1e3 * loop / scenario.steps - sum(per.values())  # the loop's own bookkeeping
        figures[mode] = {
            "realtime_factor": scenario.duration / loop,
            "realtime_factor_cpu": scenario.duration / loop_cpu,
            "realtime_factor_steps": scenario.dt / steps_s,
            "setup_s": setup,
            "realtime_factor_with_outputs": scenario.duration / (loop + outputs),
            "loop_s": loop,
            "loop_cpu_s": loop_cpu,
            "outputs_s": outputs,
            "outputs_cpu_s": outputs_cpu,
            "cpu_s": loop_cpu + outputs_cpu,
            "per_step_ms": per,
            "miqp_median_ms": float(np.median(result.solve_times) * 1e3),
        }
        f = figures[mode]
        print(
            f"  {mode:<9} {f['realtime_factor']:>10.1f}x {f['realtime_factor_cpu']:>6.1f}x "
            f"{f['realtime_factor_steps']:>6.1f}x {f['realtime_factor_with_outputs']:>7.1f}x {loop:>6.1f} "
            f"{setup:>7.2f} {loop_cpu:>6.1f} {outputs:>9.2f} "
            f"{1e3 * loop / scenario.steps:>7.2f}   {per['miqp']:.2f} | {per['rows_and_update']:.2f} | "
            f"{per['safety_filter']:.2f} | {per['gp_predict']:.2f} | {per['world']:.2f} | {per['trace']:.2f} | "
            f"{per['other']:.2f}"
        )
    if models is not None:  # GP prediction for the whole team at one step (target <= 1 ms)
        states, reps = scenario.initial_states(), []
        for _ in range(200):
            t = time.perf_counter()
            for rid, x in zip(scenario.robot_ids, states):
                models[rid].psi(x)
            reps.append(time.perf_counter() - t)
        figures["gp_team_predict_ms_median"] = float(np.median(reps) * 1e3)
        print(f"  GP prediction, whole team, per step: median {figures['gp_team_predict_ms_median']:.3f} ms")
    return figures


def main(args) -> int:
    from mrta.config import load_scenario

    kernels.compile_in_child()

    named = getattr(args, "scenario", None)
    plan = ((named, ("robust", "baseline"), None),) if named else TARGETS
    out = Path(tempfile.mkdtemp(prefix="mrta-bench-run-"))
    figures = {"load_avg_start": os.getloadavg(), "runs": {}}
    verdicts = []
    for name, modes, target in plan:
        scenario = load_scenario(name)
        if args.quick:
            scenario = replace(scenario, duration=min(scenario.duration, 20.0))
        fig = _bench_scenario(scenario, modes, args.seed, out)
        figures["runs"][scenario.name] = fig
        if target is not None:
            got = min(fig[m]["realtime_factor"] for m in modes)
            each = " / ".join(
                f"{m} {fig[m]['realtime_factor']:.1f}x (loop {fig[m]['loop_s']:.1f} s wall, "
                f"{fig[m]['loop_cpu_s']:.1f} s cpu: {fig[m]['realtime_factor_cpu']:.1f}x; steps only "
                f"{fig[m]['realtime_factor_steps']:.1f}x; with outputs "
                f"{fig[m]['realtime_factor_with_outputs']:.1f}x)"
                for m in modes
            )
            verdicts.append((f"{scenario.name} ({fig['robots']} robots) >= {target:g}x real time", each, got >= target))
    figures["load_avg_end"] = os.getloadavg()
    figures["cpus"] = os.cpu_count()
    if verdicts:
        print("targets (judged on the whole run's wall-time factor, setup included):")
        for what, got, ok in verdicts:
            print(f"  {'PASS' if ok else 'MISS'}  {what}: {got}")
        figures["targets"] = [{"target": w, "figures": g, "pass": ok} for w, g, ok in verdicts]
    load = (
        ", ".join(f"{v:.1f}" for v in figures["load_avg_start"])
        + " -> "
        + ", ".join(f"{v:.1f}" for v in figures["load_avg_end"])
    )
    print(
        f"load average {load} on {figures['cpus']} CPUs (wall-time factors fall with the load; cpu s is this "
        f"process's own time)"
    )
    if args.json:
        Path(args.json).write_text(json.dumps(figures, indent=2))
    return 0
