"""Subcommands beyond solve/bench: `run` (embedded) here; the distributed ones register theirs."""
from __future__ import annotations

import json
import sys
import time
from pathlib import Path

from mrta.errors import UserError

MODES = ("robust", "baseline", "both")


class Progress:
    """A one-line progress bar on stderr (redrawn at most ~10 times a second)."""

    def __init__(self, label: str, stream=sys.stderr):
        self.label, self.stream, self.last, self.t0 = label, stream, 0.0, time.perf_counter()

    def __call__(self, k: int, n: int) -> None:
        now = time.perf_counter()
        if k < n and now - self.last < 0.1:
            return
        self.last = now
        width = 30
        done = int(width * k / n)
        rate = k / max(now - self.t0, 1e-9)
        self.stream.write(f"\r{self.label:<16} [{'#' * done}{'.' * (width - done)}] {k}/{n} steps, "
                          f"{rate:,.0f} steps/s")
        if k >= n:
            self.stream.write("\n")
        self.stream.flush()


def write_run(result, out_dir: Path, wall_time: float) -> dict:
    """trace.csv, summary.json, the run's plots and recording.rrd in out_dir; returns the summary."""
    from mrta.plots import plot_run
    from mrta.summary import summarize
    from mrta.viz import write_trace_recording

    out_dir.mkdir(parents=True, exist_ok=True)
    result.trace.write(out_dir / "trace.csv")
    summary = summarize(result, wall_time)
    data = result.trace.arrays()
    summary["plots"] = [str(p) for p in plot_run(result.scenario, data, out_dir, result.mode)]
    summary["recording"] = str(write_trace_recording(result.scenario, data, out_dir / "recording.rrd",
                                                     recording_id=f"{result.scenario.name}-{result.mode}"))
    with open(out_dir / "summary.json", "w", encoding="utf-8") as fh:
        json.dump(summary, fh, indent=2)
    return summary


def summary_table(summaries: list) -> str:
    rows = [("mode", "E_sum final", "E<thr from", "focus s min", "s->0 hits", "task changes",
             "collisions", "left arena", "MIQP med ms", "x real time")]
    for s in summaries:
        below = s["energy_sum"]["stays_below_threshold_from_s"]
        rows.append((s["mode"], f"{s['energy_sum']['final']:.2e}", "never" if below is None else f"{below:.1f} s",
                     f"{s['focus_robot']['min_own_task_specialization']:.3f}", str(len(s["focus_robot"]["zero_hits_s"])),
                     str(len(s["focus_robot"]["task_changes"])), str(s["safety"]["collisions"]),
                     str(s["safety"]["out_of_arena"]), f"{s['solver']['median_ms']:.2f}",
                     f"{s['realtime_factor']:.1f}"))
    widths = [max(len(r[c]) for r in rows) for c in range(len(rows[0]))]
    lines = ["  ".join(v.rjust(w) for v, w in zip(r, widths)) for r in rows]
    lines.insert(1, "  ".join("-" * w for w in widths))
    return "\n".join(lines)


def _cmd_run(args) -> int:
    from mrta.embedded import run_embedded
    from mrta.plots import plot_comparison
    from mrta.scenario import ScenarioError, load_scenario

    try:
        scenario = load_scenario(args.scenario)
    except ScenarioError as exc:
        raise UserError(str(exc)) from exc
    out = Path(args.out or Path("out") / scenario.name)
    modes = ["robust", "baseline"] if args.mode == "both" else [args.mode]
    summaries, runs = [], {}
    for mode in modes:
        t0 = time.perf_counter()
        try:
            result = run_embedded(scenario, mode, args.seed, progress=Progress(f"{scenario.name} {mode}"))
        except ValueError as exc:  # e.g. a damaged model file named by the scenario
            raise UserError(str(exc)) from exc
        wall = time.perf_counter() - t0
        run_dir = out / mode if args.mode == "both" else out
        summaries.append(write_run(result, run_dir, wall))
        runs[mode] = result.trace.arrays()
    if args.mode == "both":
        plot_comparison(scenario, runs, out)
    print(f"{scenario.name}: {scenario.description}")
    print(summary_table(summaries))
    print(f"outputs in {out}/")
    return 0


def add_commands(sub) -> None:
    p = sub.add_parser("run", help="embedded run of a scenario: trace.csv, summary.json, plots, recording.rrd")
    p.add_argument("scenario", help="scenario TOML file, or a name in deploy/scenarios (exp1, exp2)")
    p.add_argument("--mode", choices=MODES, default="robust")
    p.add_argument("--out", default=None, help="output directory (default out/<scenario>)")
    p.add_argument("--seed", type=int, default=0, help="seed of the a-priori data-collection drive")
    p.set_defaults(func=_cmd_run)

    # The distributed system's processes register their own subcommands.
    from learner.node import add_command as add_learner
    from mrta.launch import add_commands as add_distributed

    add_distributed(sub)  # agent, allocator, router, launch
    add_learner(sub)  # learner
