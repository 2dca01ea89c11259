"""A real-time router's per-link budgets (`mrta router --budgets SCENARIO`, mrta.wire.keys.router_budgets): a peer
flooding a robot's keys gets a few dozen samples a second through the router, whatever it sends, and nobody
downstream receives (or pays for) the rest; a robot that joins an open team too (the rules name any robot id, one
budget per link). Loopback, a router and three client sessions of this process; counted
(no timed assertion: the bound is on samples per second of the window the test itself observed)."""

from __future__ import annotations

import threading
import time

import pytest
import zenoh
from kit import wait_matched

from mrta.config import load_scenario
from mrta.errors import UserError
from mrta.launch.router import _add_budgets
from mrta.wire import Keys, RobotState, encode
from mrta.wire.keys import HEARTBEATS_PER_S, INFO_PER_S, ROUTER_RATE_FACTOR, router_budgets
from mrta.wire.session import loopback_endpoint, zenoh_config

SC = load_scenario("exp1")
N = 3000  # samples flooded on each key, at least
FASTEST = ROUTER_RATE_FACTOR / SC.dt  # samples a second: the largest budget of a flooded key
HANG_GUARD = 60.0


def _state(rid: str, seq: int) -> bytes:
    return encode(RobotState(rid, -1, seq, 0.0, "unicycle", (0.0, 0.0, 0.0), (0.0,) * 3, (0.0, 0.0)))


def test_the_budgets_name_any_robots_keys_and_each_scenario_robots_psi_at_a_few_times_their_rate():
    from mrta.learner.node import process as learner_process
    from mrta.wire import process

    keys = Keys("lab")
    (item,) = router_budgets(keys, SC.robot_ids, SC.dt)
    assert item["flows"] == ["ingress"] and "put" in item["messages"]
    rate = {r["key_expr"]: r["freq"] for r in item["rules"]}
    assert rate.pop(keys.all_states) == rate.pop(keys.all_near) == pytest.approx(ROUTER_RATE_FACTOR / SC.dt)
    assert rate.pop(keys.all_info) == ROUTER_RATE_FACTOR * INFO_PER_S
    beats = rate.pop(keys.all_heartbeats)
    assert beats == ROUTER_RATE_FACTOR * HEARTBEATS_PER_S
    assert HEARTBEATS_PER_S >= 1 / min(process.HEARTBEAT_PERIOD, learner_process.HEARTBEAT_PERIOD)
    assert rate == {keys.psi(rid): pytest.approx(ROUTER_RATE_FACTOR / SC.dt) for rid in SC.robot_ids}


@pytest.mark.parametrize("dt", [0.0, -1.0, float("nan"), float("inf"), "0.1"])
def test_a_period_that_is_no_positive_number_is_refused(dt):
    with pytest.raises(ValueError, match="dt must be"):
        router_budgets(Keys(), SC.robot_ids, dt)


def test_a_bad_team_name_is_one_line():
    with pytest.raises(UserError, match="--team"):
        _add_budgets(zenoh.Config(), "exp1", "a b")


def test_a_router_that_links_to_another_router_refuses_budgets():
    # the link between routers carries every robot behind the other one: a link's budget would cut them
    conf = zenoh_config("router", [loopback_endpoint()], [loopback_endpoint()])
    with pytest.raises(UserError, match="--budgets: this router links to other routers"):
        _add_budgets(conf, "exp1", "default")


def _flood(flooded: list[str], robots: list[str], other: str) -> tuple[dict, float, int]:
    """At least N samples on each key of `flooded` (states of `robots` in turn) from one client, then one state on
    key `other` from another client: {key: samples a subscriber got}, the window in s from the first put to the
    last sample received, and the samples put on each key."""
    ep = loopback_endpoint()
    conf = zenoh_config("router", [], [ep])
    _add_budgets(conf, "exp1", "default")
    got: dict[str, int] = {}
    lock, last = threading.Lock(), threading.Event()
    t_last = [0.0]

    def on(sample) -> None:
        with lock:
            k = str(sample.key_expr)
            got[k] = got.get(k, 0) + 1
            t_last[0] = time.monotonic()
        if k == other:
            last.set()

    with (
        zenoh.open(conf),
        zenoh.open(zenoh_config("client", [ep])) as sub,
        zenoh.open(zenoh_config("client", [ep])) as pub,
        zenoh.open(zenoh_config("client", [ep])) as own,
    ):
        sub.declare_subscriber(Keys().everything, on)
        pubs = [pub.declare_publisher(k) for k in flooded]
        other_pub = own.declare_publisher(other)
        wait_matched(*pubs, other_pub)
        t0, seq = time.monotonic(), 0
        # N at least, and on until the flood outpaces the largest budget fourfold over its own duration (a loaded
        # host puts slower: more is put, so "most of it cut" stays true whatever the speed)
        while seq < N or (seq < 4 * (1 + FASTEST * (time.monotonic() - t0)) and time.monotonic() < t0 + HANG_GUARD):
            payload = _state(robots[seq % len(robots)], seq)
            for p in pubs:
                p.put(payload)
            seq += 1
        other_pub.put(_state("r2", 0))  # the router has kept or dropped the flood's samples before (one router)
        assert last.wait(HANG_GUARD)
        time.sleep(0.2)  # the flood's last kept samples (a hang guard of the delivery, not a bound)
    return got, t_last[0] - t0, seq


@pytest.mark.parametrize("rid", ["r1", "guest7"])  # a scenario robot, and one that joins an open team
def test_a_flood_on_a_robots_keys_is_cut_at_the_router_and_another_link_passes(rid):
    keys = Keys()
    flooded = [keys.state(rid), keys.near(rid, (0, 0)), keys.info(rid), keys.heartbeat(rid)]
    got, span, sent = _flood(flooded, [rid], keys.state("r2"))
    print(f"\n{sent} samples a key in {span:.3f} s: {dict(sorted(got.items()))}")
    assert got[keys.state("r2")] == 1  # another link's: its own budget, untouched by the flood
    rates = (FASTEST,) * 2 + (ROUTER_RATE_FACTOR * INFO_PER_S, ROUTER_RATE_FACTOR * HEARTBEATS_PER_S)
    for key, rate in zip(flooded, rates):
        assert 1 <= got.get(key, 0) <= 1 + rate * span, key  # kept ones are >= 1 / rate apart, inside the window
        assert got.get(key, 0) < sent / 2, key  # most of it cut (it outpaced every budget fourfold)


def test_one_link_flooding_many_robots_states_gets_one_robots_budget_in_all():
    keys = Keys()
    robots = [f"g{k}" for k in range(20)]
    got, span, sent = _flood([keys.state(r) for r in robots], robots, keys.state("r2"))
    kept = sum(got.get(keys.state(r), 0) for r in robots)
    print(f"\n{sent} puts on each of {len(robots)} keys in {span:.3f} s: {kept} kept")
    assert got[keys.state("r2")] == 1
    assert 1 <= kept <= 1 + ROUTER_RATE_FACTOR / SC.dt * span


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
