"""mrta.validate: one rule for ids and values, so a file that loads is a team the wire can carry."""

import pytest

from mrta import validate, wire
from mrta.allocator.instance_json import InstanceError
from mrta.config import ScenarioError, parse_scenario
from mrta.errors import UserError
from mrta.wire import Heartbeat, WireError

BAD_IDS = ["rö", "ü", "", "a" * 65, "r 1", "r/1", "r*", "r1\n", "../x", "$r", "١"]  # "١": an Arabic-Indic digit
GOOD_IDS = ["r1", "R_2", "a-b", "a" * 64, "0"]


def scenario_with_robot_id(rid):
    return {
        "robots": [{"id": rid, "kind": "single_integrator", "x": 0.0, "y": 0.0}],
        "tasks": [{"id": "t", "goal": [1.0, 0.0], "pi_star": 1.0}],
        "focus_robot": rid,
    }


@pytest.mark.parametrize("rid", BAD_IDS)
def test_an_id_the_wire_rejects_is_rejected_by_the_scenario_naming_the_key(rid):
    with pytest.raises(WireError, match="bad_id"):
        Heartbeat(rid, "agent", 0, 0.0)
    with pytest.raises(ScenarioError) as err:
        parse_scenario(scenario_with_robot_id(rid))
    assert str(err.value).startswith("robots[0].id: ")
    assert rid == "" or rid not in str(err.value)  # a rejected string is never echoed


@pytest.mark.parametrize("rid", GOOD_IDS)
def test_an_id_the_scenario_accepts_the_wire_accepts(rid):
    sc = parse_scenario(scenario_with_robot_id(rid))
    assert sc.robot_ids[0] == rid and wire.Keys("t").state(rid).endswith(f"/{rid}/state")


def test_user_file_errors_are_user_errors_and_the_wire_error_is_not():
    assert issubclass(ScenarioError, UserError) and issubclass(InstanceError, UserError)
    assert issubclass(WireError, validate.Invalid) and not issubclass(WireError, UserError)


@pytest.mark.parametrize(
    "value,bounds,reason",
    [
        (True, {}, validate.BAD_FIELD),
        ("1", {}, validate.BAD_FIELD),
        (float("nan"), {}, validate.NON_FINITE),
        (10**400, {}, validate.NON_FINITE),
        (0.0, {"positive": True}, validate.OUT_OF_RANGE),
        (-1, {"nonneg": True}, validate.OUT_OF_RANGE),
        (1.0, {"above": 1.0}, validate.OUT_OF_RANGE),
        (2, {"integer": True, "hi": 1}, validate.OUT_OF_RANGE),
        (1.5, {"integer": True}, validate.BAD_FIELD),
    ],
)
def test_number_rejections_carry_a_fixed_reason_and_name_the_field(value, bounds, reason):
    with pytest.raises(validate.Invalid) as err:
        validate.number(value, "x.y", **bounds)
    assert err.value.reason == reason and str(err.value).startswith("x.y: ")
    with pytest.raises(WireError) as err:
        validate.number(value, "x.y", error=WireError, **bounds)
    assert err.value.reason == reason and str(err.value).startswith(reason)


def test_vector_names_the_bad_item():
    assert validate.vector([0, 0.5, 1], "s", 3, lo=0, hi=1) == (0.0, 0.5, 1.0)
    with pytest.raises(validate.Invalid, match=r"^s\[1\]: must be <= 1"):
        validate.vector([0, 2, 1], "s", 3, lo=0, hi=1)
    with pytest.raises(validate.Invalid, match=r"^s: expected 3 items, got 2") as err:
        validate.vector([0, 1], "s", 3)
    assert err.value.reason == validate.BAD_SHAPE
