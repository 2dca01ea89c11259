"""mrta.wire.session, and the wire protocol over a real zenoh router on loopback.

Every session here has multicast and gossip scouting written off (except where a
test asks for gossip, which is unicast), uses explicit tcp/127.0.0.1 endpoints
on free ports, and is closed by a `with` block so no test can hang at exit.
"""

from __future__ import annotations

import argparse
import json
import queue
import time

import pytest
import zenoh

from mrta.wire import (
    Command, DropCounter, Keys, RobotState, WireError, decode_sample, encode,
)
from mrta.wire.session import (
    add_zenoh_args, config_from_args, free_tcp_port, loopback_endpoint, open_router,
    put_options, zenoh_config,
)

pytestmark = pytest.mark.timeout(60)


def get(conf: zenoh.Config, key: str):
    return json.loads(conf.get_json(key))


def test_args_defaults_and_flags():
    p = add_zenoh_args(argparse.ArgumentParser())
    a = p.parse_args([])
    assert (a.zenoh_mode, a.connect, a.listen, a.zenoh_config) == ("client", [], [], None)
    assert a.multicast_scouting is False and a.gossip_scouting is False
    a = p.parse_args(["--mode", "peer", "-e", "tcp/127.0.0.1:1", "--connect", "tcp/127.0.0.1:2",
                      "--listen", "tcp/127.0.0.1:3", "--no-multicast-scouting", "--gossip-scouting"])
    assert a.connect == ["tcp/127.0.0.1:1", "tcp/127.0.0.1:2"] and a.listen == ["tcp/127.0.0.1:3"]
    conf = config_from_args(a)
    assert get(conf, "mode") == "peer"
    assert get(conf, "connect/endpoints") == ["tcp/127.0.0.1:1", "tcp/127.0.0.1:2"]
    assert get(conf, "scouting/multicast/enabled") is False
    assert get(conf, "scouting/gossip/enabled") is True
    with pytest.raises(SystemExit):
        p.parse_args(["--mode", "zenohd"])


def test_scouting_is_off_even_if_the_file_turns_it_on(tmp_path):
    f = tmp_path / "z.json5"
    f.write_text('{ mode: "peer", scouting: { multicast: { enabled: true }, gossip: { enabled: true } },'
                 ' listen: { endpoints: ["tcp/127.0.0.1:0"] } }')
    conf = zenoh_config(None, config_file=str(f))
    assert get(conf, "mode") == "peer"
    assert get(conf, "listen/endpoints") == ["tcp/127.0.0.1:0"]  # kept: no --listen given
    assert get(conf, "scouting/multicast/enabled") is False
    assert get(conf, "scouting/gossip/enabled") is False
    assert get(zenoh_config("router", multicast=True), "scouting/multicast/enabled") is True
    with pytest.raises(ValueError):
        zenoh_config("zenohd")


def test_free_port_and_put_options():
    p = free_tcp_port()
    assert 0 < p < 65536 and loopback_endpoint(p) == f"tcp/127.0.0.1:{p}"
    o = put_options("cmd", lockstep=False)
    assert o["congestion_control"] == zenoh.CongestionControl.DROP and o["express"] is True
    assert put_options("state", lockstep=True)["congestion_control"] == zenoh.CongestionControl.BLOCK


def _exchange(mode: str, gossip: bool) -> None:
    """Router on a free port; a subscriber and a publisher in `mode` connected to it."""
    keys = Keys("test")
    ep = loopback_endpoint()
    msg = RobotState("r1", 3, 0.099, "unicycle", [0.1, 0.2, 0.3], [0.0, 0.01, 0.0], [0.1, 0.0])
    got: queue.Queue = queue.Queue()
    drops = DropCounter()
    # peers must listen somewhere for gossip to connect them to each other: loopback only
    listen = ["tcp/127.0.0.1:0"] if mode == "peer" else []

    def on_state(sample: zenoh.Sample) -> None:  # runs on a zenoh thread
        m = drops.decode_sample(sample, RobotState, topic="state")
        if m is not None:
            got.put(m)

    with open_router(ep, gossip=gossip), \
         zenoh.open(zenoh_config(mode, [ep], listen, gossip=gossip)) as sub_s, \
         zenoh.open(zenoh_config(mode, [ep], listen, gossip=gossip)) as pub_s:
        sub_s.declare_subscriber(keys.all_states, on_state)
        pub = pub_s.declare_publisher(keys.state("r1"), **put_options("state", lockstep=True))
        spoof = pub_s.declare_publisher(keys.state("r2"))
        deadline = time.monotonic() + 10
        received = None
        while received is None and time.monotonic() < deadline:
            # resend until the subscription has propagated through the router
            spoof.put(encode(msg))  # r1's state on r2's key: counted and dropped
            pub.put(encode(msg))
            try:
                received = got.get(timeout=0.2)
            except queue.Empty:
                pass
        assert received == msg
        assert drops.count("state", "spoofed") >= 1
        assert drops.count() == drops.count("state", "spoofed")


def test_robot_state_over_router_between_clients():
    _exchange("client", gossip=False)


def test_robot_state_over_router_between_peers():
    # zenoh >= 1.9: peers meet through a router only with (unicast) gossip on
    _exchange("peer", gossip=True)


def next_of_kind(events, kind, timeout=10):
    """The next event of this kind; a subscriber with history=True may repeat a PUT it already gave."""
    deadline = time.monotonic() + timeout
    while True:
        key, k, sample = events.get(timeout=max(0.01, deadline - time.monotonic()))
        if k == kind:
            return key, k, sample
        assert k == zenoh.SampleKind.PUT, k  # only a repeated PUT may be skipped


def test_liveliness_tokens_and_delete_samples():
    keys = Keys("test")
    ep = loopback_endpoint()
    events: queue.Queue = queue.Queue()
    with open_router(ep), zenoh.open(zenoh_config("client", [ep])) as watcher:
        watcher.liveliness().declare_subscriber(
            keys.all_alive("agent"), lambda s: events.put((str(s.key_expr), s.kind, s)),
            history=True)
        with zenoh.open(zenoh_config("client", [ep])) as agent:
            token = agent.liveliness().declare_token(keys.alive("agent", "r1"))
            key, kind, _ = events.get(timeout=10)
            assert (key, kind) == (keys.alive("agent", "r1"), zenoh.SampleKind.PUT)
            # a get right after the subscriber saw the token can still come back empty
            # (seen on 1.10.2): membership should come from the subscriber; retry here
            deadline, alive = time.monotonic() + 10, []
            while not alive and time.monotonic() < deadline:
                replies = watcher.liveliness().get(keys.all_alive(), timeout=2)
                alive = [str(r.ok.key_expr) for r in replies if r.ok is not None]
                time.sleep(0.05)
            assert alive == [keys.alive("agent", "r1")]
            token.undeclare()
            key, kind, sample = next_of_kind(events, zenoh.SampleKind.DELETE)
            assert kind == zenoh.SampleKind.DELETE and sample.payload.to_bytes() == b""
            # a DELETE sample is never a message
            with pytest.raises(WireError, match="empty"):
                decode_sample(sample, Command)
            token = agent.liveliness().declare_token(keys.alive("agent", "r1"))
            assert events.get(timeout=10)[1] == zenoh.SampleKind.PUT
        # the agent's session closed without undeclaring: its token goes away too
        key, kind, _ = next_of_kind(events, zenoh.SampleKind.DELETE)
        assert (key, kind) == (keys.alive("agent", "r1"), zenoh.SampleKind.DELETE)
