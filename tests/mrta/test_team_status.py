"""`mrta team status`: the team's processes from their liveliness tokens, each with its newest heartbeat.

The listing is taken only once the viewer's session has the tokens and r1's heartbeats routed to it (a
handshake): a token or a beat put just before the router knows it or the subscription is not there yet, and
on a loaded host that window is long. The waits are hang guards.
"""

from __future__ import annotations

import threading
import time

import zenoh

from mrta.launch.team_status import format_status, team_status
from mrta.wire import Heartbeat, Keys, encode
from mrta.wire.process import Heartbeater
from mrta.wire.session import zenoh_config


def _client(ep: str):
    return zenoh.open(zenoh_config("client", [ep], ()))


def test_status_lists_each_token_with_its_heartbeat(router):
    ep, _ = router
    keys = Keys("blue")
    with _client(ep) as procs, _client(ep) as viewer:
        alive = [
            keys.alive("agent", "r1", "00aa"),
            keys.alive("allocator", "allocator", "00bb"),
            Keys("red").alive("agent", "r9", "00cc"),  # another team's
        ]
        tokens = [procs.liveliness().declare_token(k) for k in alive]
        beats = Heartbeater(procs, keys, "r1", "agent", period=0.05)
        forged = procs.declare_publisher(keys.heartbeat("allocator"))  # its key's name, another process's payload

        def keep_beating():
            beats.beat()
            forged.put(encode(Heartbeat("r1", "agent", 10**6, 0.0)))

        heard = threading.Event()
        routed = viewer.declare_subscriber(keys.heartbeat("r1"), lambda _: heard.set())  # kept during the listing
        _until(lambda: keep_beating() or heard.wait(0.02))
        _until(lambda: {str(r.ok.key_expr) for r in viewer.liveliness().get("mrta/*/alive/**") if r.ok} == set(alive))
        got = _status_while(viewer, keep_beating)
        routed.undeclare()
        for t in tokens:
            t.undeclare()
    assert [(m.role, m.name, m.instance) for m in got] == [("agent", "r1", "00aa"), ("allocator", "allocator", "00bb")]
    r1, alloc = got
    assert r1.heartbeat_seq is not None and r1.heartbeat_seq < 10**6  # the forged copy was not taken for r1's
    assert alloc.heartbeat_seq is None  # the allocator's loop said nothing (the forged one is not its own)
    text = format_status(got, "blue")
    assert text.splitlines()[0].split() == ["ROLE", "NAME", "INSTANCE", "HEARTBEAT"]
    assert "r1" in text and "00bb" in text and text.splitlines()[2].endswith("-")


def _until(ready, guard: float = 60.0) -> None:
    end = time.monotonic() + guard  # a hang guard
    while not ready():
        assert time.monotonic() < end, "the routes never came up"


def _status_while(viewer, beat):
    """team_status with heartbeats put meanwhile (a thread: the status waits on its own)."""
    done = threading.Event()

    def pump():
        while not done.is_set():
            beat()
            done.wait(0.02)

    t = threading.Thread(target=pump, daemon=True)
    t.start()
    try:
        return team_status(
            viewer, "blue", wait=5.0
        )  # it ends at 5 s (the allocator is silent); r1's route is up already
    finally:
        done.set()
        t.join()


def test_status_of_an_empty_team_says_so(router):
    ep, _ = router
    with _client(ep) as viewer:
        got = team_status(viewer, "nobody", wait=0.0)
    assert got == [] and format_status(got, "nobody") == "no mrta process alive in team 'nobody'"
