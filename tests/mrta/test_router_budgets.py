"""A real-time router's per-link budgets (`mrta router --budgets SCENARIO`, mrta.wire.keys.router_budgets): a peer
flooding a robot's keys gets a few dozen samples a second through the router, whatever it sends, and nobody
downstream receives (or pays for) the rest. Loopback, a router and two client sessions of this process; counted
(no timed assertion: the bound is on samples per second of the window the test itself observed)."""

from __future__ import annotations

import threading
import time

import pytest
import zenoh

from mrta.config import load_scenario
from mrta.errors import UserError
from mrta.launch.router import _add_budgets
from mrta.wire import Keys, RobotState, encode
from mrta.wire.keys import INFO_PER_S, ROUTER_RATE_FACTOR, router_budgets
from mrta.wire.session import loopback_endpoint, zenoh_config

SC = load_scenario("exp1")
N = 3000  # samples flooded on each key
HANG_GUARD = 60.0


def _state(rid: str, seq: int) -> bytes:
    return encode(RobotState(rid, -1, seq, 0.0, "unicycle", (0.0, 0.0, 0.0), (0.0,) * 3, (0.0, 0.0)))


def test_the_budgets_name_every_robots_keys_at_a_few_times_their_rate():
    keys = Keys("lab")
    (item,) = router_budgets(keys, SC.robot_ids, SC.dt)
    assert item["flows"] == ["ingress"] and "put" in item["messages"]
    rate = {r["key_expr"]: r["freq"] for r in item["rules"]}
    for rid in SC.robot_ids:
        for key in (keys.state(rid), keys.near_own(rid), keys.psi(rid)):
            assert rate[key] == pytest.approx(ROUTER_RATE_FACTOR / SC.dt)
        assert rate[keys.info(rid)] == ROUTER_RATE_FACTOR * INFO_PER_S
    assert len(rate) == 4 * len(SC.robot_ids)


@pytest.mark.parametrize("dt", [0.0, -1.0, float("nan"), float("inf"), "0.1"])
def test_a_period_that_is_no_positive_number_is_refused(dt):
    with pytest.raises(ValueError, match="dt must be"):
        router_budgets(Keys(), SC.robot_ids, dt)


def test_a_bad_team_name_is_one_line():
    with pytest.raises(UserError, match="--team"):
        _add_budgets(zenoh.Config(), "exp1", "a b")


def test_a_flood_on_a_robots_keys_is_cut_at_the_router_and_the_others_keys_pass():
    ep = loopback_endpoint()
    conf = zenoh_config("router", [], [ep])
    _add_budgets(conf, "exp1", "default")
    keys = Keys()
    flooded = [keys.state("r1"), keys.near("r1", (0, 0)), keys.info("r1")]
    got: dict[str, int] = {}
    lock, last = threading.Lock(), threading.Event()
    t_last = [0.0]

    def on(sample) -> None:
        with lock:
            k = str(sample.key_expr)
            got[k] = got.get(k, 0) + 1
            t_last[0] = time.monotonic()
        if k == keys.state("r2"):
            last.set()

    with (
        zenoh.open(conf),
        zenoh.open(zenoh_config("client", [ep])) as sub,
        zenoh.open(zenoh_config("client", [ep])) as pub,
    ):
        sub.declare_subscriber(keys.everything, on)
        pubs = [pub.declare_publisher(k) for k in flooded]
        other = pub.declare_publisher(keys.state("r2"))
        time.sleep(0.5)  # routes in place (a hang guard of the routing, not a bound)
        t0 = time.monotonic()
        for seq in range(N):
            payload = _state("r1", seq)
            for p in pubs:
                p.put(payload)
        other.put(_state("r2", 0))  # after the flood on the same link: it arrives after every sample kept
        assert last.wait(HANG_GUARD)
    span = t_last[0] - t0
    print(f"\n{N} samples a key in {span:.3f} s: {dict(sorted(got.items()))}")
    assert got[keys.state("r2")] == 1  # another robot's key: its own budget, untouched by r1's flood
    for key, rate in zip(flooded, (ROUTER_RATE_FACTOR / SC.dt,) * 2 + (ROUTER_RATE_FACTOR * INFO_PER_S,)):
        assert 1 <= got.get(key, 0) <= 1 + rate * span, key  # kept ones are >= 1 / rate apart, inside the window
        assert got.get(key, 0) < N / 10, key


def test_a_lockstep_launch_has_no_router_budgets_and_a_realtime_one_has_them():
    from mrta.cli import build_parser
    from mrta.launch.plan import plan_from_args

    for realtime in (False, True):
        args = build_parser().parse_args(["launch", "exp1", "--team", "lab"] + (["--realtime"] if realtime else []))
        local = "tcp/127.0.0.1:7000"
        plan = plan_from_args(args, SC, [local], [local], "r", [])
        router = build_parser().parse_args(plan.router.argv[1:])
        assert (router.budgets is not None) == realtime and router.team == ("lab" if realtime else "default")
        if realtime:
            assert load_scenario(router.budgets).robot_ids == SC.robot_ids
