"""A run's results and where they go: trace.csv, summary.json, plots, recording.rrd, the summary table.

The embedded run and the distributed allocator both end here, so their outputs
are the same files written by the same code.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

from mrta.run.tables import render

if TYPE_CHECKING:
    from mrta.config import Scenario
    from mrta.run.trace import Trace


@dataclass
class RunResult:
    """Everything a run produced: the trace, the safety counts, the events and the timings."""

    scenario: Scenario
    mode: str
    seed: int
    trace: Trace
    violations: dict
    events: dict
    timing: dict  # seconds per part, summed over the run
    solve_times: list = field(default_factory=list)
    statuses: dict = field(default_factory=dict)
    filter_fallbacks: int = 0
    learner: dict | None = None  # online learning: refits, late fits, models (embedded.learner_summary)

    @classmethod
    def from_stats(cls, stats, scenario, mode: str, seed: int, trace, violations: dict, events: dict) -> RunResult:
        """From the mrta.allocator.team_step.RunStats a run accumulated."""
        return cls(
            scenario,
            mode,
            seed,
            trace,
            violations,
            events,
            dict(stats.timing),
            list(stats.solve_times),
            dict(stats.statuses),
            stats.filter_fallbacks,
        )


def write_run(result, out_dir: Path, wall_time: float) -> dict:
    """trace.csv, summary.json, the run's plots and recording.rrd in out_dir; returns the summary."""
    from mrta.run.plots import plot_run
    from mrta.run.summary import summarize
    from mrta.run.viz import write_trace_recording

    out_dir.mkdir(parents=True, exist_ok=True)
    result.trace.write(out_dir / "trace.csv")
    summary = summarize(result, wall_time)
    data = result.trace.arrays()
    summary["plots"] = [str(p) for p in plot_run(result.scenario, data, out_dir, result.mode)]
    summary["recording"] = str(
        write_trace_recording(
            result.scenario, data, out_dir / "recording.rrd", recording_id=f"{result.scenario.name}-{result.mode}"
        )
    )
    with open(out_dir / "summary.json", "w", encoding="utf-8") as fh:
        json.dump(summary, fh, indent=2)
    return summary


def summary_table(summaries: list) -> str:
    """One row per run summary (mode, final energy sum, focus robot, safety, solver time, speed): text to print."""
    head = (
        "mode",
        "E_sum final",
        "E<thr from",
        "focus s min",
        "s->0 hits",
        "task changes",
        "collisions",
        "left arena",
        "MIQP med ms",
        "x real time",
    )
    rows = []
    for s in summaries:
        below = s["energy_sum"]["stays_below_threshold_from_s"]
        rows.append(
            (
                s["mode"],
                f"{s['energy_sum']['final']:.2e}",
                "never" if below is None else f"{below:.1f} s",
                f"{s['focus_robot']['min_own_task_specialization']:.3f}",
                str(len(s["focus_robot"]["zero_hits_s"])),
                str(len(s["focus_robot"]["task_changes"])),
                str(s["safety"]["collisions"]),
                str(s["safety"]["out_of_arena"]),
                f"{s['solver']['median_ms']:.2f}",
                f"{s['realtime_factor']:.1f}",
            )
        )
    return render(head, rows, left=1)


def write_outputs(result, out_dir: Path, wall: float, full: bool, record: str | None = None) -> dict:
    """trace.csv and summary.json first (fast); with `full`, then the plots and recording.rrd too.

    The fast part comes first so that a SIGKILL during the slow one (a Ctrl-C while the plots
    are drawn, then the launcher's grace period) still leaves the trace and the summary.
    """
    from mrta.run.summary import summarize

    out_dir.mkdir(parents=True, exist_ok=True)
    result.trace.write(out_dir / "trace.csv")
    summary = summarize(result, wall)
    summary["plots"] = []
    summary["recording"] = record
    summary["interrupted"] = not full
    with open(out_dir / "summary.json", "w", encoding="utf-8") as fh:
        json.dump(summary, fh, indent=2)
    if full:
        summary = write_run(result, out_dir, wall)  # the same trace and summary, plus plots and .rrd
        summary["interrupted"] = False
        with open(out_dir / "summary.json", "w", encoding="utf-8") as fh:
            json.dump(summary, fh, indent=2)
    return summary
