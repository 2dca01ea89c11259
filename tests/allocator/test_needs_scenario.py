"""Needs in scenario files (docs/method.md sec. 12): parsed, checked before any run with the task named,
and met by the allocator over a run of the shipped capabilities.toml."""

import subprocess
import sys

import numpy as np
import pytest
from kit import CHILD_GUARD

from mrta.config.scenario import ScenarioError, load_scenario, parse_scenario, read_toml, resolve_path
from mrta.config.team import scenario_allocator


def _data():
    return read_toml(resolve_path("capabilities"))


def test_capabilities_scenario_parses_kinds_robots_and_tasks():
    sc = load_scenario("capabilities")
    caps = {r.id: dict(r.capabilities) for r in sc.robots}
    assert caps["scout_a"] == {"camera": 1.0} and caps["carrier_b"] == {"payload_kg": 2.0} and caps["rover_a"] == {}
    survey = sc.tasks[0]
    assert (survey.n_min, survey.n_max, dict(survey.requires)) == (2, 2, {"camera": 2.0})
    assert sc.allow_idle


@pytest.mark.parametrize(
    "edit,needle",
    [
        (lambda d: d["tasks"][0].update(requires={"camera": 3.0}), "tasks[0]: task 'survey': requires camera 3"),
        (lambda d: d["tasks"][1].update(requires={"payload_kg": 5}), "tasks[1]: task 'haul': requires payload_kg 5"),
        (lambda d: d["tasks"][1].update(n_min=3, n_max=3), "n_min sums to 7 over the tasks, but only 6 robots"),
        (lambda d: d["tasks"][2].update(n_min=2, n_max=1), "tasks[2].n_min: 2 is more than n_max 1"),
        (lambda d: d["team"].update(allow_idle=False), "n_max sums to 5 < 6 robots"),
        (lambda d: d["team"].update(allow_idle="yes"), "team.allow_idle"),
        (lambda d: d["robots"][2].update(capabilities={"payload_kg": -1}), "robots[2].capabilities.payload_kg"),
        (lambda d: d["capabilities"].update(boat={"camera": 1}), "capabilities.boat"),
        (lambda d: d["tasks"][3].update(n_max=1.5), "tasks[3].n_max"),
        (lambda d: d["tasks"][3].update(requires={"camera": 1.0}), "cannot be met together"),
    ],
)
def test_needs_no_allocation_meets_are_refused_naming_the_key(edit, needle):
    data = _data()
    edit(data)
    with pytest.raises(ScenarioError) as err:
        parse_scenario(data)
    assert needle in str(err.value) and "\n" not in str(err.value)


def test_mrta_run_refuses_an_unmeetable_file_with_one_line_and_status_2(tmp_path):
    text = (
        resolve_path("capabilities").read_text().replace("requires = { camera = 2.0 }", "requires = { camera = 5.0 }")
    )
    path = tmp_path / "bad.toml"
    path.write_text(text)
    proc = subprocess.run(
        [sys.executable, "-m", "mrta.cli", "run", str(path), "--headless", "--out", str(tmp_path / "out")],
        capture_output=True,
        text=True,
        timeout=CHILD_GUARD,
    )
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1 and "survey" in proc.stderr


def test_the_allocator_meets_the_head_counts_and_requirements_and_idles_one_robot():
    sc = load_scenario("capabilities")
    alloc = scenario_allocator(sc, "baseline")
    ids, models, states = sc.robot_ids, sc.models(), sc.initial_states()
    decision = alloc.step(ids, models, states, t=0.0)
    top = np.asarray(decision.top)
    assert decision.status == "optimal"
    heads = np.bincount(top[top >= 0], minlength=4)
    assert heads.tolist() == [2, 1, 1, 1] and int(np.sum(top < 0)) == 1
    held = dict(zip(ids, top.tolist()))
    assert held["scout_a"] == held["scout_b"] == 0  # the two cameras on survey
    assert held["carrier_a"] == 1 or held["carrier_b"] == 1  # a payload on haul
    (idle,) = [i for i, m in enumerate(top) if m < 0]
    towards = np.array(sc.robots[idle].park) - decision.points[idle]  # the idle carrier drives to its park
    assert sc.robots[idle].park and decision.w[idle] @ towards > 0.0


def test_robots_lost_at_run_time_give_a_status_with_the_task_named():
    sc = load_scenario("capabilities")
    alloc = scenario_allocator(sc, "baseline")
    keep = [i for i, rid in enumerate(sc.robot_ids) if rid != "scout_b"]  # one camera left for survey's two
    ids = [sc.robot_ids[i] for i in keep]
    models, states = sc.models(), sc.initial_states()
    decision = alloc.step(ids, [models[i] for i in keep], [states[i] for i in keep], t=0.0)
    assert decision.status == "infeasible" and "survey" in decision.stats["reason"]
    assert np.all(np.isfinite(decision.w))


def test_a_guest_has_its_kinds_capabilities_not_the_first_robots():
    from mrta.config.guests import with_guest

    sc = load_scenario("capabilities")
    quad = with_guest(sc, "scout_c", "single_integrator", [0.5, 0.9]).robots[-1]
    rover = with_guest(sc, "rover_c", "unicycle", [0.5, 0.9]).robots[-1]
    assert dict(quad.capabilities) == {"camera": 1.0} and rover.capabilities == ()


def test_the_allocator_gives_a_joining_robot_its_kinds_capabilities():
    from mrta.config.team import team_config

    cfg = team_config(load_scenario("capabilities"), "baseline")
    assert cfg.capability("scout_c", "single_integrator") == {"camera": 1.0}
    assert cfg.capability("carrier_a", "unicycle") == {"payload_kg": 2.0} and cfg.capability("x", "unicycle") == {}
