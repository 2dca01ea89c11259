"""The instance JSON contract: `solve_instance` and `mrta solve`, including every rejection."""

import copy
import json
import math
import subprocess
import sys

import numpy as np
import pytest
from kit import CHILD_GUARD

from mrta.allocator import InstanceError, solve_instance
from mrta.allocator.enumerate import solve_by_enumeration
from mrta.allocator.instance_json import parse_instance

GOOD = {
    "C": 1000.0,
    "l": 0.001,
    "kappa": 100.0,
    "delta_max": 1000.0,
    "pi_star": [0.5, 0.5],
    "robots": [
        {"s": [1, 0.5], "u_max": [0.2, 0.2], "Lg": [[-1, 0], [0, 1]], "r": [0.1, 0.05]},
        {"s": [0.2, 1], "u_max": [0.2, 0.2], "Lg": [[1, 1], [0.5, -1]], "r": [0.2, 0.1]},
    ],
}


def test_solution_has_the_contract_fields_and_is_the_optimum():
    out = solve_instance(GOOD)
    assert out["status"] == "optimal"
    assert len(out["alpha"]) == 2 and all(sum(row) == 1 for row in out["alpha"])
    assert np.shape(out["u"]) == (2, 2) and np.shape(out["delta"]) == (2, 2)
    problem, _ = parse_instance(GOOD)
    assert out["objective"] == pytest.approx(solve_by_enumeration(problem).objective, rel=1e-6)
    json.dumps(out)  # plain JSON types only


def mutate(path, value):
    data = copy.deepcopy(GOOD)
    target = data
    for key in path[:-1]:
        target = target[key]
    if value is KeyError:
        del target[path[-1]]
    else:
        target[path[-1]] = value
    return data


@pytest.mark.parametrize(
    "path,value,field",
    [
        (("C",), KeyError, "C"),
        (("kappa",), 1.0, "kappa"),
        (("kappa",), 0.5, "kappa"),
        (("delta_max",), 0.0, "delta_max"),
        (("delta_max",), -1.0, "delta_max"),
        (("l",), "big", "l"),
        (("pi_star",), [], "pi_star"),
        (("T",), [1.0], "T"),
        (("robots",), [], "robots"),
        (("robots", 0, "s"), [1.5, 0.5], "robots[0].s[0]"),
        (("robots", 0, "s"), [-0.1, 0.5], "robots[0].s[0]"),
        (("robots", 1, "s"), [0.5], "robots[1].s"),
        (("robots", 0, "Lg"), [[1, 0]], "robots[0].Lg"),
        (("robots", 0, "Lg"), [[1, 0], [0, 1, 2]], "robots[0].Lg[1]"),
        (("robots", 1, "r"), KeyError, "robots[1].r"),
        (("robots", 0, "u_max"), [0.2, 0.0], "robots[0].u_max[1]"),
        (("robots", 0, "bogus"), 1, "robots[0].bogus"),
        (("extra",), 1, "extra"),
    ],
)
def test_malformed_instances_name_the_field(path, value, field):
    with pytest.raises(InstanceError) as err:
        solve_instance(mutate(path, value))
    assert str(err.value).startswith(field)


@pytest.mark.parametrize("bad", [math.nan, math.inf])
def test_non_finite_numbers_are_rejected(bad):
    with pytest.raises(InstanceError, match=r"robots\[1\].r\[0\]: must be finite"):
        solve_instance(mutate(("robots", 1, "r"), [bad, 0.1]))


def run_cli(tmp_path, text):
    path = tmp_path / "instance.json"
    path.write_text(text)
    return subprocess.run(
        [sys.executable, "-m", "mrta.cli", "solve", str(path)], capture_output=True, text=True, timeout=CHILD_GUARD
    )


def test_cli_prints_solution_json(tmp_path):
    proc = run_cli(tmp_path, json.dumps(GOOD))
    assert proc.returncode == 0, proc.stderr
    assert json.loads(proc.stdout)["status"] == "optimal"


@pytest.mark.parametrize(
    "text,needle",
    [
        ('{"C": 1', "invalid JSON"),
        (json.dumps(mutate(("kappa",), 1.0)), "kappa"),
        (json.dumps(mutate(("robots", 0, "s"), [2, 0])), "robots[0].s[0]"),
        ('{"C": NaN}', "C"),
    ],
)
def test_cli_rejects_malformed_files_with_one_line_and_status_2(tmp_path, text, needle):
    proc = run_cli(tmp_path, text)
    assert proc.returncode == 2
    assert "Traceback" not in proc.stderr and proc.stdout == ""
    assert len(proc.stderr.strip().splitlines()) == 1 and needle in proc.stderr


def test_cli_missing_file(tmp_path):
    proc = subprocess.run(
        [sys.executable, "-m", "mrta.cli", "solve", str(tmp_path / "nope.json")],
        capture_output=True,
        text=True,
        timeout=CHILD_GUARD,
    )
    assert proc.returncode == 2 and "cannot read" in proc.stderr and "Traceback" not in proc.stderr


def test_infeasible_instance_reports_status_and_fallback():
    data = mutate(("robots", 1, "r"), [1e4, 1e4])
    out = solve_instance(data)
    assert out["status"] == "infeasible" and out["infeasible_robots"] == [1]
    assert out["u"][1] == [0.0, 0.0] and "fallback" in out
