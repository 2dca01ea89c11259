"""The persistence figures (mrta.run.persistence) on hand-made traces: the first approach is not counted, a
task never approached misses the target, a step above the threshold with nobody away charging counts."""

from __future__ import annotations

import numpy as np

from mrta.run.persistence import THRESHOLD, persistence


def _trace(tasks: list[list[str]], energies: list[list[float]], charges: list[list[float]]) -> dict:
    """Per step k, per robot j: tasks[k][j], energies[k][j], charges[k][j]."""
    rows = [(k, f"r{j + 1}", t, e, c) for k, step in enumerate(zip(tasks, energies, charges)) for j, (t, e, c) in
            enumerate(zip(*step))]  # fmt: skip
    cols = list(zip(*rows))
    return {
        "step": np.array(cols[0]),
        "robot": np.array(cols[1]),
        "task": np.array(cols[2]),
        "energy": np.array(cols[3], dtype=float),
        "charge": np.array(cols[4], dtype=float),
    }


FAR, NEAR = 4 * THRESHOLD, THRESHOLD / 4


def test_the_first_approach_is_not_counted_and_a_later_gap_is():
    tasks = [["west"]] * 5
    energies = [[FAR], [FAR], [NEAR], [FAR], [NEAR]]  # two steps of approach, then one step away
    figures = persistence(_trace(tasks, energies, [[10.0]] * 5), ["west"], ["station"])
    assert figures["tasks"]["west"] == {"above_excused": 0, "above": 1, "approached": True}
    assert not figures["target"]


def test_a_task_never_approached_misses_the_target():
    figures = persistence(_trace([["west"]] * 3, [[FAR]] * 3, [[10.0]] * 3), ["west"], ["station"])
    assert figures["tasks"]["west"]["above"] == 0 and not figures["tasks"]["west"]["approached"]
    assert not figures["target"]


def test_a_gap_while_its_robot_charges_is_excused_and_an_empty_battery_misses():
    tasks = [["west", "east"], ["station", "east"], ["station", "east"], ["west", "east"]]
    energies = [[NEAR, NEAR], [FAR, NEAR], [FAR, NEAR], [NEAR, NEAR]]
    charges = [[5.0, 9.0], [4.0, 8.0], [9.0, 7.0], [12.0, 6.0]]
    figures = persistence(_trace(tasks, energies, charges), ["west", "east"], ["station"])
    assert figures["tasks"]["west"] == {"above_excused": 2, "above": 0, "approached": True}
    assert figures["target"] and figures["robots"]["r1"] == {"min_charge": 4.0, "charges": 1}
    charges[2][1] = 0.0
    assert not persistence(_trace(tasks, energies, charges), ["west", "east"], ["station"])["target"]
