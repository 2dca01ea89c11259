"""A run's results and where they go: trace.csv, summary.json, plots, recording.rrd, the summary table.

The embedded run and the distributed allocator both end here, so their outputs
are the same files written by the same code.
"""

from __future__ import annotations

import json
import os
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

from mrta.errors import UserError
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
    tasks: dict | None = None  # per task: its life and holders (mrta.run.mission.mission_summary)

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
    from mrta.run.viz_trace import write_trace_recording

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


# The summary table's columns: (title, what it means), the legend printed under the table.
SUMMARY_COLUMNS = (
    ("mode", "robust (the GP's box in the rows) or baseline (no disturbance model)"),
    ("E_sum final", "sum over robots of the squared task energies at the end (0: every task done)"),
    ("E<thr from", "time from which E_sum stays below its threshold to the end (never: it does not)"),
    ("focus s min", "lowest specialization of the focus robot for the task it holds"),
    ("s->0 hits", "times the focus robot's specialization for its task fell to ~0"),
    ("task changes", "top-task changes over all robots, and the robot with the most"),
    ("switch-backs", "task changes undone within a few steps (the allocation flipping), all robots"),
    ("taken over", "when another robot first holds the focus robot's initial task (never: nobody does)"),
    ("collisions", "robot pairs closer than a robot diameter, counted per step"),
    ("left arena", "robot-steps outside the arena"),
    ("MIQP med ms", "median time of the task-allocation MIQP per step"),
    ("x real time", "simulated time over the run's wall time"),
)


def _changes_cell(per_robot: dict) -> str:
    """'62 (r3: 30)': the total over the robots and the robot with the most."""
    if not per_robot:
        return "0"
    worst = max(per_robot, key=lambda rid: per_robot[rid])
    total = sum(per_robot.values())
    return f"{total} ({worst}: {per_robot[worst]})" if total else "0"


def _seconds_or_never(value) -> str:
    return "never" if value is None else f"{value:.1f} s"


def summary_table(summaries: list, legend: bool = True) -> str:
    """One row per run summary, then a line per column saying what it means (with `legend`): text to print."""
    head = tuple(title for title, _ in SUMMARY_COLUMNS)
    rows = []
    for s in summaries:
        focus = s["focus_robot"]
        rows.append(
            (
                s["mode"],
                f"{s['energy_sum']['final']:.2e}",
                _seconds_or_never(s["energy_sum"]["stays_below_threshold_from_s"]),
                f"{focus['min_own_task_specialization']:.3f}",
                str(len(focus["zero_hits_s"])),
                _changes_cell(s["task_changes"]),
                str(s["switch_backs"]["total"]),
                _seconds_or_never(focus["initial_task_taken_over_at_s"]),
                str(s["safety"]["collisions"]),
                str(s["safety"]["out_of_arena"]),
                f"{s['solver']['median_ms']:.2f}",
                f"{s['realtime_factor']:.1f}",
            )
        )
    table = render(head, rows, left=1)
    if not legend:
        return table
    focus_ids = sorted({s["focus_robot"]["id"] for s in summaries})
    width = max(len(title) for title, _ in SUMMARY_COLUMNS)
    lines = [f"  {title:<{width}}  {meaning}" for title, meaning in SUMMARY_COLUMNS]
    return "\n".join([table, f"columns (focus robot: {', '.join(focus_ids)}):", *lines])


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


def output_dir(path: Path, flag: str = "--out") -> Path:
    """The run's output directory, created and checked writable before the run; UserError naming `flag` if not."""
    path = Path(path)
    try:
        path.mkdir(parents=True, exist_ok=True)
        if not path.is_dir():
            raise NotADirectoryError(20, "not a directory")
        fd, probe = tempfile.mkstemp(dir=path, prefix=".mrta-write-test-")
        os.close(fd)
        os.unlink(probe)
    except OSError as exc:
        raise UserError(f"{flag} {path}: not a writable directory ({exc.strerror or exc})") from None
    return path


def save(write, result, out_dir: Path, *args, **kwargs) -> tuple[dict, Path]:
    """`write(result, out_dir, ...)`; if out_dir fails at the end (a full disk, removed, unmounted), the same
    outputs in a new directory under the system's temporary one. Returns (its summary, where it wrote)."""
    try:
        return write(result, out_dir, *args, **kwargs), out_dir
    except OSError as exc:
        fallback = Path(tempfile.mkdtemp(prefix=f"mrta-{result.scenario.name}-"))
        import logging

        logging.getLogger("mrta").error(
            "%s: cannot write the outputs (%s): writing them to %s/", out_dir, exc, fallback
        )
        return write(result, fallback, *args, **kwargs), fallback
