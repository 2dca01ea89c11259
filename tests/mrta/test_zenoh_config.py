"""mrta.wire.session, and the wire protocol over a real zenoh router on loopback.

Every session here has multicast and gossip scouting written off (except where a
test asks for gossip, which is unicast), uses explicit tcp/127.0.0.1 endpoints
on free ports, and is closed by a `with` block so no test can hang at exit.
"""

from __future__ import annotations

import argparse
import json
import queue
import socket
import time

import pytest
import zenoh
from kit import CHILD_GUARD

from mrta.wire import (
    Command,
    DropCounter,
    Keys,
    RobotState,
    WireError,
    decode_sample,
    encode,
)
from mrta.wire.session import (
    TX_QUEUE_SIZE,
    ConfigError,
    add_zenoh_args,
    check_exposure,
    config_from_args,
    free_tcp_port,
    loopback_endpoint,
    open_router,
    put_options,
    zenoh_config,
)

# s a test waits for a message before it fails: a hang guard (messages come in ms on a quiet machine; peers
# meeting through gossip, or anything at load 14 on 2 cores, can take seconds), never a speed bound
HANG_GUARD = 30.0
pytestmark = pytest.mark.timeout(4 * HANG_GUARD)


def get(conf: zenoh.Config, key: str):
    return json.loads(conf.get_json(key))


def test_args_defaults_and_flags():
    p = add_zenoh_args(argparse.ArgumentParser())
    a = p.parse_args([])
    assert (a.zenoh_mode, a.connect, a.listen, a.zenoh_config) == (None, [], [], None)  # None: file's, else client
    assert get(config_from_args(a), "mode") == "client"
    assert a.multicast_scouting is False and a.gossip_scouting is False
    a = p.parse_args(
        [
            "--zenoh-mode",
            "peer",
            "-e",
            "tcp/127.0.0.1:1",
            "--connect",
            "tcp/127.0.0.1:2",
            "--listen",
            "tcp/127.0.0.1:3",
            "--no-multicast-scouting",
            "--gossip-scouting",
        ]
    )
    assert a.connect == ["tcp/127.0.0.1:1", "tcp/127.0.0.1:2"] and a.listen == ["tcp/127.0.0.1:3"]
    conf = config_from_args(a)
    assert get(conf, "mode") == "peer"
    assert get(conf, "connect/endpoints") == ["tcp/127.0.0.1:1", "tcp/127.0.0.1:2"]
    assert get(conf, "scouting/multicast/enabled") is False
    assert get(conf, "scouting/gossip/enabled") is True
    with pytest.raises(SystemExit):
        p.parse_args(["--zenoh-mode", "zenohd"])


def test_scouting_is_off_even_if_the_file_turns_it_on(tmp_path):
    # a file that turns scouting on contradicts mrta's required settings: an error naming the key
    # (never a silent override); with the matching flag it is what was asked for
    f = tmp_path / "z.json5"
    f.write_text(
        '{ mode: "peer", scouting: { multicast: { enabled: true }, gossip: { enabled: true } },'
        ' listen: { endpoints: ["tcp/127.0.0.1:0"] } }'
    )
    with pytest.raises(ConfigError, match="scouting/multicast/enabled = true"):
        zenoh_config(None, config_file=str(f))
    conf = zenoh_config(None, config_file=str(f), multicast=True, gossip=True)
    assert get(conf, "mode") == "peer"
    assert get(conf, "listen/endpoints") == ["tcp/127.0.0.1:0"]  # kept: no --listen given
    assert get(conf, "scouting/multicast/enabled") is True
    f.write_text('{ mode: "peer", listen: { endpoints: ["tcp/127.0.0.1:0"] } }')
    conf = zenoh_config(None, config_file=str(f))
    assert get(conf, "scouting/multicast/enabled") is False
    assert get(conf, "scouting/gossip/enabled") is False
    assert get(zenoh_config("router", multicast=True), "scouting/multicast/enabled") is True
    with pytest.raises(ValueError):
        zenoh_config("zenohd")


def test_a_config_file_is_the_base_and_required_settings_are_merged_in(tmp_path):
    f = tmp_path / "z.json5"
    f.write_text(
        '{ mode: "router", listen: { endpoints: ["tcp/127.0.0.1:7001"] },'
        ' connect: { endpoints: ["tcp/127.0.0.1:7002"] },'
        " transport: { link: { tx: { lease: 5000 } } } }"
    )
    conf = zenoh_config(None, config_file=str(f))
    assert get(conf, "mode") == "router"  # the file's mode and endpoints are kept
    assert get(conf, "listen/endpoints") == ["tcp/127.0.0.1:7001"]
    assert get(conf, "connect/endpoints") == ["tcp/127.0.0.1:7002"]
    assert get(conf, "transport/link/tx/lease") == 5000  # the file's own settings too
    assert get(conf, "transport/link/tx/queue/size") == TX_QUEUE_SIZE  # was dropped with a file before
    assert get(conf, "transport/unicast/qos/enabled") is True
    # a flag overrides the file's endpoints and mode
    conf = zenoh_config("client", ["tcp/127.0.0.1:7003"], (), str(f))
    assert get(conf, "mode") == "client" and get(conf, "connect/endpoints") == ["tcp/127.0.0.1:7003"]
    # default_listen (mrta router's loopback default) only where neither flag nor file gives one
    assert get(zenoh_config("router", config_file=str(f), default_listen=["tcp/127.0.0.1:9"]), "listen/endpoints") == [
        "tcp/127.0.0.1:7001"
    ]
    assert get(zenoh_config("router", default_listen=["tcp/127.0.0.1:9"]), "listen/endpoints") == ["tcp/127.0.0.1:9"]
    # deeper queues than required are kept; shallower ones, or QoS off, are contradictions
    f.write_text(
        "{ transport: { link: { tx: { queue: { size: { control: 4, real_time: 16, interactive_high: 16,"
        " interactive_low: 16, data_high: 16, data: 16, data_low: 16, background: 16 } } } } } }"
    )
    assert get(zenoh_config(None, config_file=str(f)), "transport/link/tx/queue/size")["control"] == 4
    f.write_text("{ transport: { link: { tx: { queue: { size: { data: 4 } } } } } }")
    with pytest.raises(ConfigError, match="transport/link/tx/queue/size"):
        zenoh_config(None, config_file=str(f))
    f.write_text("{ transport: { unicast: { qos: { enabled: false } } } }")
    with pytest.raises(ConfigError, match="transport/unicast/qos/enabled"):
        zenoh_config(None, config_file=str(f))
    f.write_text('{ mode: "router", ')
    with pytest.raises(ConfigError, match=str(f)):
        zenoh_config(None, config_file=str(f))


def test_plaintext_beyond_loopback_is_refused_without_insecure(tmp_path):
    for ep in (
        "tcp/127.0.0.1:7447",
        "tcp/[::1]:7447",
        "tcp/localhost:7447",
        "tls/0.0.0.0:7447",
        "tls/192.168.1.2:7447",
    ):
        check_exposure([ep])
    for ep in ("tcp/0.0.0.0:7447", "tcp/[::]:7447", "tcp/192.168.1.2:7447", "udp/10.0.0.1:7447", "tcp/robot-host:7447"):
        with pytest.raises(ConfigError, match="--insecure"):
            check_exposure([ep])
        check_exposure([ep], insecure=True)
    # the same check holds for endpoints that come from a --config file
    p = add_zenoh_args(argparse.ArgumentParser())
    f = tmp_path / "z.json5"
    f.write_text('{ mode: "router", listen: { endpoints: ["tcp/0.0.0.0:7447"] } }')
    with pytest.raises(ConfigError, match="--insecure"):
        config_from_args(p.parse_args(["--config", str(f)]))
    assert get(config_from_args(p.parse_args(["--config", str(f), "--insecure"])), "mode") == "router"


def test_the_command_line_refuses_plaintext_listen_beyond_loopback():
    import subprocess
    import sys

    for argv in (
        ["router", "--listen", "tcp/0.0.0.0:7447"],
        ["launch", "exp1", "--listen", "tcp/0.0.0.0:7447", "--viewer", "none"],
    ):
        r = subprocess.run(
            [sys.executable, "-m", "mrta.cli", *argv], capture_output=True, text=True, timeout=CHILD_GUARD
        )
        assert r.returncode == 2, r.stderr
        lines = r.stderr.strip().splitlines()
        assert len(lines) == 1 and "--insecure" in lines[0] and "Traceback" not in r.stderr, r.stderr


def test_free_port_and_put_options():
    p = free_tcp_port()
    assert 0 < p < 65536 and loopback_endpoint(p) == f"tcp/127.0.0.1:{p}"
    o = put_options("cmd", lockstep=False)
    assert o["congestion_control"] == zenoh.CongestionControl.DROP and o["express"] is False
    assert put_options("cmd", lockstep=True)["express"] is True
    assert put_options("state", lockstep=True)["congestion_control"] == zenoh.CongestionControl.BLOCK


@pytest.mark.parametrize(
    "worker,count,share", [("", "", (12000, 22000)), ("gw0", "2", (12000, 17000)), ("gw1", "2", (17000, 22000))]
)
def test_free_port_below_the_ephemeral_range_and_per_test_worker(monkeypatch, worker, count, share):
    """Outgoing connections take their local ports from 32768 up, so a port found free there may be taken
    before its listener binds it; two pytest-xdist workers must not pick the same port either."""
    monkeypatch.setenv("PYTEST_XDIST_WORKER", worker)
    monkeypatch.setenv("PYTEST_XDIST_WORKER_COUNT", count)
    ports = {free_tcp_port() for _ in range(50)}
    assert all(share[0] <= p < share[1] for p in ports) and len(ports) > 40
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:  # and it is free
        s.bind(("127.0.0.1", ports.pop()))


def _exchange(mode: str, gossip: bool) -> None:
    """Router on a free port; a subscriber and a publisher in `mode` connected to it."""
    keys = Keys("test")
    ep = loopback_endpoint()
    msg = RobotState("r1", 3, 3, 0.099, "unicycle", [0.1, 0.2, 0.3], [0.0, 0.01, 0.0], [0.1, 0.0])
    got: queue.Queue = queue.Queue()
    drops = DropCounter()
    # peers must listen somewhere for gossip to connect them to each other: loopback only
    listen = ["tcp/127.0.0.1:0"] if mode == "peer" else []

    def on_state(sample: zenoh.Sample) -> None:  # runs on a zenoh thread
        m = drops.decode_sample(sample, RobotState, topic="state")
        if m is not None:
            got.put(m)

    with (
        open_router(ep, gossip=gossip),
        zenoh.open(zenoh_config(mode, [ep], listen, gossip=gossip)) as sub_s,
        zenoh.open(zenoh_config(mode, [ep], listen, gossip=gossip)) as pub_s,
    ):
        sub_s.declare_subscriber(keys.all_states, on_state)
        pub = pub_s.declare_publisher(keys.state("r1"), **put_options("state", lockstep=True))
        spoof = pub_s.declare_publisher(keys.state("r2"))
        deadline = time.monotonic() + HANG_GUARD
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
        # the spoofed copy was put first, but peers may also meet directly (gossip): it can come second, or the
        # copy put before the route was complete may be lost (a loaded machine): it is put again while waiting
        while drops.count("state", "spoofed") == 0 and time.monotonic() < deadline:
            spoof.put(encode(msg))
            time.sleep(0.05)
        assert drops.count("state", "spoofed") >= 1
        assert drops.count() == drops.count("state", "spoofed")


def test_robot_state_over_router_between_clients():
    _exchange("client", gossip=False)


def test_robot_state_over_router_between_peers():
    # zenoh >= 1.9: peers meet through a router only with (unicast) gossip on
    _exchange("peer", gossip=True)


def next_of_kind(events, kind, timeout=HANG_GUARD):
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
            keys.all_alive("agent"), lambda s: events.put((str(s.key_expr), s.kind, s)), history=True
        )
        with zenoh.open(zenoh_config("client", [ep])) as agent:
            token = agent.liveliness().declare_token(keys.alive("agent", "r1", "i1"))
            key, kind, _ = events.get(timeout=HANG_GUARD)
            assert (key, kind) == (keys.alive("agent", "r1", "i1"), zenoh.SampleKind.PUT)
            # a get right after the subscriber saw the token can still come back empty
            # (seen on 1.10.2): membership should come from the subscriber; retry here
            deadline, alive = time.monotonic() + HANG_GUARD, []
            while not alive and time.monotonic() < deadline:
                replies = watcher.liveliness().get(keys.all_alive(), timeout=2)
                alive = [str(r.ok.key_expr) for r in replies if r.ok is not None]
                time.sleep(0.05)
            assert alive == [keys.alive("agent", "r1", "i1")]
            token.undeclare()
            key, kind, sample = next_of_kind(events, zenoh.SampleKind.DELETE)
            assert kind == zenoh.SampleKind.DELETE and sample.payload.to_bytes() == b""
            # a DELETE sample is never a message
            with pytest.raises(WireError, match="empty"):
                decode_sample(sample, Command)
            token = agent.liveliness().declare_token(keys.alive("agent", "r1", "i1"))
            assert events.get(timeout=HANG_GUARD)[1] == zenoh.SampleKind.PUT
        # the agent's session closed without undeclaring: its token goes away too
        key, kind, _ = next_of_kind(events, zenoh.SampleKind.DELETE)
        assert (key, kind) == (keys.alive("agent", "r1", "i1"), zenoh.SampleKind.DELETE)
