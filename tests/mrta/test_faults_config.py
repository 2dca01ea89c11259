"""`[[faults]]` tables (mrta/config/faults.py): parsed from a scenario or a --faults file; bad ones name the key."""

import subprocess
import sys

import pytest
from kit import CHILD_GUARD

from mrta.config import FaultSpec, ScenarioError, load_faults, parse_scenario

BASE = {
    "name": "t",
    "duration": 10.0,
    "robots": [
        {"id": "a", "kind": "unicycle", "x": 0.0, "y": 0.0},
        {"id": "b", "kind": "single_integrator", "x": 0.5, "y": 0.0},
    ],
    "tasks": [{"id": "g1", "goal": [1.0, 0.5], "pi_star": 1.0}],
}


def with_faults(*faults):
    return dict(BASE, faults=list(faults))


def test_faults_parse_sorted_by_time():
    sc = parse_scenario(
        with_faults(
            {"t": 5.0, "process": "router", "action": "restart"},
            {"t": 1, "process": "a", "action": "stop", "duration": 2.5},
            {"t": 3.0, "process": "allocator", "action": "kill"},
        )
    )
    assert sc.faults == (
        FaultSpec(1.0, "a", "stop", 2.5),
        FaultSpec(3.0, "allocator", "kill"),
        FaultSpec(5.0, "router", "restart"),
    )
    assert sc.faults[0].end == 3.5 and sc.faults[0].label() == "a stop 2.5 s at 1 s"
    assert parse_scenario(BASE).faults == ()


@pytest.mark.parametrize(
    "fault,message",
    [
        ({"t": 1.0, "process": "a"}, "faults[0].action: missing"),
        ({"t": 1.0, "process": "a", "action": "pause"}, "faults[0].action: not one of kill, restart, stop"),
        ({"t": 1.0, "process": "zz", "action": "kill"}, "faults[0].process: not one of a, b, allocator"),
        ({"process": "a", "action": "kill"}, "faults[0].t: missing"),
        ({"t": -1.0, "process": "a", "action": "kill"}, "faults[0].t: must be >= 0"),
        ({"t": "soon", "process": "a", "action": "kill"}, "faults[0].t: expected a number"),
        ({"t": 10.0, "process": "a", "action": "kill"}, "faults[0].t: 10 s is not inside the run (10 s)"),
        ({"t": 1.0, "process": "a", "action": "stop"}, "faults[0].duration: missing"),
        ({"t": 1.0, "process": "a", "action": "stop", "duration": 0}, "faults[0].duration: must be > 0"),
        ({"t": 1.0, "process": "a", "action": "kill", "duration": 1.0}, 'faults[0].duration: only a "stop" lasts'),
        ({"t": 1.0, "process": "a", "action": "kill", "when": 1}, "faults[0].when: unknown key"),
    ],
)
def test_bad_faults_name_the_key(fault, message):
    with pytest.raises(ScenarioError, match=None) as err:
        parse_scenario(with_faults(fault))
    assert message in str(err.value)


def test_a_fault_inside_a_stop_of_the_same_process_is_rejected():
    with pytest.raises(ScenarioError, match="falls inside allocator stop 2 s at 1 s"):
        parse_scenario(
            with_faults(
                {"t": 1.0, "process": "allocator", "action": "stop", "duration": 2.0},
                {"t": 2.0, "process": "allocator", "action": "kill"},
            )
        )


def test_faults_is_an_array_of_tables():
    with pytest.raises(ScenarioError, match=r"faults: expected an array of tables"):
        parse_scenario(dict(BASE, faults={"t": 1.0}))


def test_faults_file_and_shipped_demo(tmp_path):
    path = tmp_path / "f.toml"
    path.write_text('[[faults]]\nt = 2.0\nprocess = "b"\naction = "restart"\n', encoding="utf-8")
    assert load_faults(str(path), ["a", "b"]) == (FaultSpec(2.0, "b", "restart"),)
    path.write_text('[[faults]]\nt = 2.0\nprocess = "b"\naction = "restart"\nname = "x"\n[extra]\n', encoding="utf-8")
    with pytest.raises(ScenarioError, match=r"f.toml: extra: unknown key"):
        load_faults(str(path), ["a", "b"])
    demo = load_faults("demo", ["r1", "r2", "r3", "r4"], 1300 * 0.033)  # a bare name: the shipped plans
    assert {f.process for f in demo} == {"allocator", "r2", "r4", "learner", "router"}
    assert {f.action for f in demo} == {"kill", "stop", "restart"}


def test_launch_rejects_bad_faults_before_starting_anything(tmp_path):
    path = tmp_path / "f.toml"
    path.write_text('[[faults]]\nt = 1.0\nprocess = "learner"\naction = "kill"\n', encoding="utf-8")
    r = subprocess.run(
        [
            sys.executable,
            "-m",
            "mrta.cli",
            "launch",
            "exp1",
            "--mode",
            "baseline",
            "--viewer",
            "none",
            "--faults",
            str(path),
        ],
        capture_output=True,
        text=True,
        timeout=CHILD_GUARD,
    )
    assert r.returncode != 0 and "Traceback" not in r.stderr
    assert "faults[0].process: no learner runs in baseline mode" in r.stderr
    path.write_text('[[faults]]\nt = 1.0\nprocess = "router"\naction = "kill"\n', encoding="utf-8")
    r = subprocess.run(
        [
            sys.executable,
            "-m",
            "mrta.cli",
            "launch",
            "exp1",
            "--viewer",
            "none",
            "--faults",
            str(path),
            "--connect",
            "tcp/127.0.0.1:9",
        ],
        capture_output=True,
        text=True,
        timeout=CHILD_GUARD,
    )
    assert r.returncode != 0 and "faults[0].process: no router is started here" in r.stderr
