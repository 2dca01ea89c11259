"""`mrta bench online`: real-time online learning, `mrta launch exp1 --realtime --online`, measured.

    mrta bench online [--instances RUNS] [--quick] [--json FILE]

Each run starts the whole distributed system in real time (the learner online from no data; no viewer)
for the scenario's 120 s and reads its outputs and the learner's stats. Refits run on a timer, so which
model answers which state depends on the machine and the figures vary from run to run: that is why this
is a benchmark, and the claims test runs the deterministic embedded mode (tests/system/test_online.py).
Per run it prints PASS/MISS against that test's claims (mrta.run.summary): done (final energy sum < 1e-3,
100x below the baseline's 0.59), focus (r1 holds its task over the last 30 s with s > 0.5), falls (r1's
specialization falls to ~0 in <= 2 episodes, all before 60 s); plus switch-backs, the largest share of
steps with a task change over the last 20 s, Psi timeouts, the fit times and the answer latency during a
fit. --quick: one run of 40 s, figures only.
"""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

QUICK_STEPS = 1212  # 40 s
CYCLE_WINDOW_S = 20.0


def _cycle_share(data: dict) -> float:
    """The largest share, over robots, of the last CYCLE_WINDOW_S s of steps at which the robot's task changed."""
    from mrta.run.trace import robot_series

    out = 0.0
    for rid in sorted(set(data["robot"])):
        rs = robot_series(data, rid)
        task = rs["task"][rs["t"] >= rs["t"][-1] - CYCLE_WINDOW_S]
        if len(task) > 1:
            out = max(out, float(np.mean(task[1:] != task[:-1])))
    return out


def one_run(out: Path, steps: int | None, seed: int, baseline_final: float) -> dict:
    """One real-time online launch; its figures."""
    from mrta.run.summary import online_claims
    from mrta.run.trace import load_trace

    cmd = [
        sys.executable,
        "-m",
        "mrta.cli",
        "launch",
        "exp1",
        "--realtime",
        "--online",
        "--viewer",
        "none",
        "--out",
        str(out),
        "--seed",
        str(seed),
    ]
    if steps is not None:
        cmd += ["--steps", str(steps)]
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1", MPLBACKEND="Agg", PYTHONUNBUFFERED="1")
    proc = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=900)
    if proc.returncode != 0 or not (out / "trace.csv").exists():
        return {"error": f"launch exited with {proc.returncode}: {proc.stderr[-1500:]}"}
    m = re.search(r"learner: INFO stats (\{.*\})", proc.stderr)
    learner = json.loads(m.group(1)) if m else {}
    data = load_trace(out / "trace.csv")
    summary = json.loads((out / "summary.json").read_text())
    fig = {
        "steps": summary["steps"],
        "final_energy_sum": summary["energy_sum"]["final"],
        "below_threshold_from_s": summary["energy_sum"]["stays_below_threshold_from_s"],
        "switch_backs": summary["switch_backs"]["total"],
        "cycle_share_last_20s": _cycle_share(data),
        "psi_timeouts": summary["allocator_events"].get("psi_timeouts", 0),
        "collisions": summary["safety"]["collisions"],
        "fit_ms": {k: learner[k] for k in ("fit_theta_kept", "fit_optimised") if k in learner},
        "latency_during_fit_ms": learner.get("latency", {}).get("during_fit"),
        "model_versions": {r: v["model_version"] for r, v in learner.get("robots", {}).items()},
    }
    if steps is None:
        fig["claims"] = online_claims(data, summary["focus_robot"]["id"], baseline_final)
    return fig


def main(args) -> int:
    runs = 1 if args.quick else (args.instances or 1)
    steps = QUICK_STEPS if args.quick else None
    from mrta.config import load_scenario
    from mrta.run.embedded import run_embedded
    from mrta.run.trace import energy_sum_series

    out = Path(tempfile.mkdtemp(prefix="mrta-bench-online-"))
    baseline_final = float(energy_sum_series(run_embedded(load_scenario("exp1"), "baseline", 0).trace.arrays())[1][-1])
    results = []
    print(
        f"mrta launch exp1 --realtime --online: {runs} run(s){' of 40 s (quick)' if args.quick else ''}; "
        f"load average {os.getloadavg()[0]:.2f}"
    )
    for k in range(runs):
        fig = one_run(out / f"run{k}", steps, args.seed, baseline_final)
        results.append(fig)
        if "error" in fig:
            print(f"run {k}: ERROR {fig['error']}")
            continue
        fits = ", ".join(f"{name[4:]} median {v['median_ms']} ms (n {v['n']})" for name, v in fig["fit_ms"].items())
        lat = fig["latency_during_fit_ms"] or {}
        print(
            f"run {k}: final energy sum {fig['final_energy_sum']:.2e} (below 1e-3 from "
            f"{fig['below_threshold_from_s']} s), switch-backs {fig['switch_backs']}, task changes at "
            f"{fig['cycle_share_last_20s']:.2f} of the last 20 s of steps, Psi timeouts {fig['psi_timeouts']}, "
            f"collisions {fig['collisions']}"
        )
        print(
            f"        fits: {fits or 'none'}; Psi answer while fitting: p99 {lat.get('p99_ms', '-')} ms; "
            f"model versions {fig['model_versions']}"
        )
        for name, (value, ok) in fig.get("claims", {}).items():
            print(f"        {name:<34} {value!s:<40} {'PASS' if ok else 'MISS'}")
    claimed = [f for f in results if "claims" in f]
    if claimed:
        n_ok = sum(all(ok for _, ok in f["claims"].values()) for f in claimed)
        print(f"every claim held in {n_ok} of {len(claimed)} run(s) -> {'PASS' if n_ok == len(claimed) else 'MISS'}")
    print(f"load average at the end {os.getloadavg()[0]:.2f}; outputs in {out}/")
    if args.json:
        Path(args.json).write_text(json.dumps(results, indent=2, default=str))
    return 0
