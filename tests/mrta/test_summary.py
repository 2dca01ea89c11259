"""mrta.run.summary: figures measured from a trace (here: hand-made traces with known answers)."""

import numpy as np

from mrta.run.summary import SWITCH_BACK_STEPS, switch_backs, task_changes


def _trace(tasks: str) -> dict:
    """One robot "r1" holding the task named by each character, one step each."""
    n = len(tasks)
    return {
        "step": np.arange(n),
        "t": np.arange(n) * 0.033,
        "robot": np.array(["r1"] * n, dtype=object),
        "task": np.array([f"t{c}" for c in tasks], dtype=object),
    }


def test_a_change_undone_within_the_window_is_a_switch_back():
    flip = _trace("1" * 5 + "2" + "1" * 5)  # t1 -> t2 -> t1 at once: the first change is undone
    assert [(o, n) for _, o, n in switch_backs(flip, "r1")] == [("t1", "t2")]
    assert len(task_changes(flip, "r1")) == 2
    # a 2-cycle at the control rate: every change but the last is undone
    cycle = _trace("12" * 20)
    assert len(switch_backs(cycle, "r1")) == len(task_changes(cycle, "r1")) - 1 == 38


def test_a_change_that_lasts_is_not_a_switch_back():
    w = SWITCH_BACK_STEPS
    assert switch_backs(_trace("1" * 5 + "2" * (w + 1) + "1" * 5), "r1") == []  # back only after w + 1 steps
    assert len(switch_backs(_trace("1" * 5 + "2" * w + "1" * 5), "r1")) == 1  # back after exactly w steps
    assert switch_backs(_trace("1" * 5 + "2" * 3 + "3" * 30), "r1") == []  # handed on, never back to t1


def test_falls_close_together_are_one_episode():
    from mrta.run.summary import FALL_MERGE_S, fall_episodes

    assert fall_episodes([10.0, 10.0 + FALL_MERGE_S, 30.0, 40.0, 40.5]) == [[10.0, 15.0], [30.0], [40.0, 40.5]]
    assert fall_episodes([]) == []
