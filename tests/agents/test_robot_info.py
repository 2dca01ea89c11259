"""A robot's body declares its model (kind and limits); the agent announces it (RobotInfo) and the allocator
plans with it, within bounds: the kind must be the scenario's, every value within the kind's plausible range."""

from __future__ import annotations

import pytest
from kit import FakeSample

from mrta.allocator.node.inbox import TeamInbox
from mrta.config import load_scenario
from mrta.sim.kinds import Unicycle, make_model, model_params
from mrta.wire import OUT_OF_RANGE, DropCounter, Keys, RobotInfo, WireError, check_key, decode, encode

SC = load_scenario("exp2")  # "ground" a unicycle, "quad_top" and "quad_bottom" single integrators
KEYS = Keys("default")


def _info(robot, kind, **params):
    return RobotInfo(robot, kind, tuple(params), tuple(params.values()))


def test_a_model_round_trips_through_its_parameters_and_the_wire():
    tb3 = Unicycle(v_max=0.22, omega_max=2.84)
    assert make_model("unicycle", model_params(tb3)) == tb3
    msg = _info("ground", "unicycle", **model_params(tb3))
    assert decode(encode(msg), RobotInfo) == msg
    check_key(msg, KEYS.info("ground"))
    assert KEYS.for_message(msg) == "mrta/default/robot/ground/info"


@pytest.mark.parametrize(
    "params",
    [
        {"speed": 1.0},
        {"v_max": 0.0},
        {"v_max": 11.0},
        {"v_max": 0.31},  # above any ground robot of this arena's scale
        {"omega_max": -1.0},
        {"l_p": float("inf")},
        {"l_p": 1e-13},  # inside the old (0, 10]: made the team filter's output map singular, froze everyone
        {"l_p": 0.5},  # ten times the default look-ahead
        {"v_max": 1e-9},
    ],
)
def test_implausible_or_unknown_parameters_are_refused(params):
    with pytest.raises(WireError) as err:
        _info("ground", "unicycle", **params)
    assert err.value.reason in (OUT_OF_RANGE, "non_finite")
    with pytest.raises(ValueError):
        make_model("unicycle", params)


def test_the_allocator_plans_with_the_announced_model_and_refuses_the_wrong_kind():
    drops = DropCounter()
    inbox = TeamInbox(SC, drops)
    assert inbox.models["ground"] == Unicycle()  # the scenario kind's until the body speaks
    inbox.on_info(FakeSample(KEYS.info("ground"), encode(_info("ground", "unicycle", v_max=0.22, omega_max=2.84))))
    assert inbox.models["ground"] == Unicycle(v_max=0.22, omega_max=2.84)
    before = dict(inbox.models)
    inbox.on_info(
        FakeSample(KEYS.info("quad_top"), encode(_info("quad_top", "unicycle", v_max=0.3)))
    )  # q1 is a single integrator
    inbox.on_info(
        FakeSample(KEYS.info("ground"), encode(_info("quad_top", "single_integrator", speed_max=0.3)))
    )  # spoofed: not its key
    inbox.on_info(FakeSample(KEYS.info("zz"), encode(_info("zz", "unicycle", v_max=0.3))))  # not in the scenario
    inbox.on_info(FakeSample(KEYS.info("ground"), b"\x00garbage"))
    assert inbox.models == before
    assert drops.count("info") == 4
    assert drops.count("info", OUT_OF_RANGE) == 1


def test_the_kinds_plausible_ranges_hold_the_robots_this_arena_has():
    """The defaults and a TurtleBot3 Burger's and Waffle's limits are inside; a look-ahead of a quarter or four
    times the default is the edge."""
    for model in [Unicycle(), Unicycle(v_max=0.22, omega_max=2.84), Unicycle(v_max=0.26, omega_max=1.82)]:
        assert make_model("unicycle", model_params(model)) == model
    assert make_model("unicycle", {"l_p": 0.0125}).l_p == 0.0125 and make_model("unicycle", {"l_p": 0.2}).l_p == 0.2
    with pytest.raises(ValueError, match="l_p"):
        make_model("unicycle", {"l_p": 0.0124})
