"""`mrta router` on a busy port waits for it (mrta.launch.router.open_retrying): a router killed with clients
leaves its port's connections in TIME_WAIT and zenoh binds without SO_REUSEADDR, so the scripted `restart` of
the router (tests/system/test_network_faults.py) was refused at once and the team never resumed. The port is
held busy here by the test itself and released once the router has said it is waiting: no timed assertion."""

from __future__ import annotations

import socket
import threading
import time

import pytest
import zenoh

from mrta.errors import UserError
from mrta.launch.router import BUSY, open_retrying

HANG_GUARD = 120.0  # s, a loaded host's start of a child


def _wait_for(pred, what: str) -> None:
    deadline = time.monotonic() + HANG_GUARD
    while not pred():
        assert time.monotonic() < deadline, f"hang guard: {what}"
        time.sleep(0.05)


def test_a_router_started_on_a_busy_port_waits_for_it_and_is_ready_once_it_is_free(mrta_child):
    holder = socket.socket()
    holder.bind(("127.0.0.1", 0))
    holder.listen()
    port = holder.getsockname()[1]
    try:
        router = mrta_child(["router", "--listen", f"tcp/127.0.0.1:{port}"], "router")
        _wait_for(lambda: "retrying" in router.stderr or not router.running, "the router's busy-port line")
        assert router.running, router.stderr  # the old code exited 2 here: "Address already in use"
        assert not router.ready.is_set()
    finally:
        holder.close()
    router.wait_ready(HANG_GUARD)
    with socket.create_connection(("127.0.0.1", port), timeout=HANG_GUARD):
        pass  # the port is the router's now
    assert router.stop() == 0


def _failing(errors: list, result="session"):
    calls = []

    def open_session():
        calls.append(1)
        if len(calls) <= len(errors):
            raise zenoh.ZError(errors[len(calls) - 1])
        return result

    return open_session, calls


@pytest.mark.parametrize("busy", [1, 3, 6])
def test_a_busy_port_is_retried_until_the_session_opens(busy):
    open_session, calls = _failing([f"Can not create a new TCP listener: {BUSY} (os error 98)"] * busy)
    assert open_retrying(open_session, threading.Event(), 60.0) == "session"
    assert len(calls) == busy + 1


def test_any_other_zenoh_error_is_one_line_at_once():
    open_session, calls = _failing(["Invalid endpoint"])
    with pytest.raises(UserError, match="zenoh: Invalid endpoint"):
        open_retrying(open_session, threading.Event(), 60.0)
    assert len(calls) == 1


def test_a_port_still_busy_after_the_wait_is_one_line():
    open_session, _ = _failing([BUSY] * 1000)
    with pytest.raises(UserError, match=BUSY):
        open_retrying(open_session, threading.Event(), 0.0)


def test_a_stop_while_the_port_is_busy_ends_without_a_session():
    stop = threading.Event()
    stop.set()
    open_session, calls = _failing([BUSY] * 1000)
    assert open_retrying(open_session, stop, 60.0) is None
    assert len(calls) == 1
