"""The run summary table says what happened: task changes of every robot, switch-backs, a take-over, a legend."""

from __future__ import annotations

from mrta.run.outputs import SUMMARY_COLUMNS, summary_table


def _summary(mode="robust", changes=None, switch_backs=0, taken_over=None) -> dict:
    return {
        "mode": mode,
        "energy_sum": {"final": 3.1e-9, "stays_below_threshold_from_s": 41.25},
        "focus_robot": {
            "id": "r1",
            "min_own_task_specialization": 0.991,
            "zero_hits_s": [],
            "task_changes": [],
            "initial_task_taken_over_at_s": taken_over,
        },
        "task_changes": {"r1": 0, "r2": 2, "r3": 30, "r4": 30} if changes is None else changes,
        "switch_backs": {"total": switch_backs},
        "safety": {"collisions": 0, "out_of_arena": 0},
        "solver": {"median_ms": 0.42},
        "realtime_factor": 61.0,
    }


def _row(text: str, mode: str) -> list[str]:
    (line,) = [ln for ln in text.splitlines() if ln.split("|")[0].strip() == mode]
    return [cell.strip() for cell in line.split("|")]


def _column(title: str) -> int:
    return [t for t, _ in SUMMARY_COLUMNS].index(title)


def test_task_changes_count_every_robot_and_name_the_worst():
    text = summary_table([_summary()])
    assert _row(text, "robust")[_column("task changes")] == "62 (r3: 30)"  # not r1's 0


def test_no_task_change_is_a_plain_zero():
    text = summary_table([_summary(changes={"r1": 0, "r2": 0})])
    assert _row(text, "robust")[_column("task changes")] == "0"


def test_switch_backs_and_the_take_over_are_in_the_table():
    text = summary_table([_summary(switch_backs=7, taken_over=24.7), _summary("baseline")])
    robust, baseline = _row(text, "robust"), _row(text, "baseline")
    assert robust[_column("switch-backs")] == "7" and robust[_column("taken over")] == "24.7 s"
    assert baseline[_column("taken over")] == "never"


def test_every_column_has_a_legend_line():
    text = summary_table([_summary()])
    legend = text.split("columns (focus robot: r1):\n", 1)[1].splitlines()
    assert [line.split("  ")[1].strip() for line in legend] == [title for title, _ in SUMMARY_COLUMNS]
    assert all(meaning.strip() for _, meaning in SUMMARY_COLUMNS)
    assert "columns" not in summary_table([_summary()], legend=False)
