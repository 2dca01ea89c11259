"""A robot beyond the scenario list, as its process reads it (docs/missions.md sec. 4): `[team] open` and `mrta agent
--id ID --kind K --pose X,Y`; each bad value is one line naming the key or flag, exit 2, before anything starts."""

from __future__ import annotations

import pytest

from mrta import cli
from mrta.config import ScenarioError, load_scenario, parse_scenario
from mrta.config.files import read_toml, resolve_path
from mrta.config.guests import with_guest

SC = load_scenario("exp1")


def test_team_open_is_read_and_checked():
    data = read_toml(resolve_path("exp1"))
    assert parse_scenario(data).open is False
    assert parse_scenario({**data, "team": {"open": True}}).open is True
    for team, key in (({"open": "yes"}, "team.open"), ({"opened": True}, "team.opened"), (1, "team")):
        with pytest.raises(ScenarioError, match=key):
            parse_scenario({**data, "team": team})


def test_a_guest_is_added_as_a_robot_of_the_scenario_or_refused_naming_the_flag():
    sc = with_guest(SC, "r9", "single_integrator", [0.0, 0.5])
    assert sc.robot_ids == [*SC.robot_ids, "r9"] and sc.robots[-1].kind == "single_integrator"
    assert (sc.robots[-1].x, sc.robots[-1].y, sc.robots[-1].s) == (0.0, 0.5, ())
    assert with_guest(SC, "r9", "unicycle", [0.0, 0.5, 1.5]).robots[-1].theta == 1.5
    for rid, kind, pose, flag in (
        ("r1", "unicycle", [0.0, 0.5], "--id"),  # taken
        ("r/9", "unicycle", [0.0, 0.5], "--id"),
        ("r9", "hovercraft", [0.0, 0.5], "--kind"),
        ("r9", "unicycle", [9.0, 0.5], "--pose"),  # outside the arena
        ("r9", "unicycle", [0.0], "--pose"),
        ("r9", "unicycle", [0.0, float("nan")], "--pose"),
    ):
        with pytest.raises(ScenarioError, match=flag):
            with_guest(SC, rid, kind, pose)


@pytest.mark.parametrize(
    "extra, says",
    [
        ([], "--kind and --pose"),  # a robot not in the scenario without them
        (["--kind", "unicycle"], "--kind and --pose"),
        (["--kind", "unicycle", "--pose", "a,b"], "--pose"),
        (["--kind", "boat", "--pose", "0,0.5"], "--kind"),
    ],
)
def test_mrta_agent_refuses_a_bad_guest_in_one_line(extra, says, capsys):
    assert cli.main(["agent", "--id", "r9", "--scenario", "exp1", *extra]) == 2
    err = capsys.readouterr().err.strip()
    assert says in err and len(err.splitlines()) == 1 and "Traceback" not in err, err


def test_mrta_agent_refuses_kind_and_pose_for_a_robot_of_the_scenario(capsys):
    assert cli.main(["agent", "--id", "r1", "--scenario", "exp1", "--kind", "unicycle", "--pose", "0,0"]) == 2
    assert "for a robot not in the scenario" in capsys.readouterr().err
