"""Connection churn on the router's TLS port from another host (network namespaces, root only).

zenoh's TLS accept loop sleeps 100 ms after each failed handshake (zenoh issue 2685), so 30 connect-and-close a
second from anywhere keep every new session out; the per-source packet filter of docs/deploy.md sec. 8
(mrta.secure.firewall) lets a restarted robot back in. The router runs on h1 with that filter, the churn comes
from h2, the restarted robot is a session opened from h3 with r3's identity. Asserted: it opens (the bound is
generous: a loaded machine). Printed: how long it took, and the same without the filter (not asserted: that is
zenoh's behaviour, which may change).
"""

from __future__ import annotations

import shutil
import subprocess
import sys
import time

import pytest
from kit import READY_GUARD

from mrta.secure.firewall import iptables_rules
from mrta.wire.session import free_tcp_port

CHURN = 30  # connect-and-close a second, no certificate
CHURN_S = 4.0  # of churn before the robot restarts: without the filter ~80 connections queue up, ~8 s to drain

CHURN_CODE = """
import socket, sys, time
host, port, rate = sys.argv[1], int(sys.argv[2]), float(sys.argv[3])
t0, n = time.monotonic(), 0
while True:
    try:
        socket.create_connection((host, port), timeout=0.5).close()
    except OSError:
        pass
    n += 1
    time.sleep(max(0.0, t0 + n / rate - time.monotonic()))
"""

HOLD_CODE = """
import socket, sys, time
held = []
for _ in range(int(sys.argv[3])):  # as fast as it can: the limit lets a burst through, then 2 a second
    try:
        held.append(socket.create_connection((sys.argv[1], int(sys.argv[2])), timeout=0.2))
    except OSError:
        pass
time.sleep(1.0)
for s in held:
    s.close()
print(len(held))
"""
HOLD = 100  # idle connections tried at once: each one held costs zenoh's accept loop 100 ms when it ends

OPEN_CODE = """
import sys, time, zenoh
t = time.monotonic()
with zenoh.open(zenoh.Config.from_file(sys.argv[1])):
    print(f"opened {time.monotonic() - t:.3f}")
"""


def _netns(hosts, host: int, *argv: str) -> list:
    return ["ip", "netns", "exec", hosts.ns[host], *argv]


def _open_seconds(hosts, identity, timeout: float) -> float | None:
    """A robot process starting on h3: the seconds its session took to open, None if it failed or was late."""
    t = time.monotonic()
    try:
        r = subprocess.run(
            _netns(hosts, 2, sys.executable, "-c", OPEN_CODE, str(identity)),
            capture_output=True,
            text=True,
            timeout=timeout,
        )
    except subprocess.TimeoutExpired:
        print(f"\nno session opened within {timeout} s")
        return None
    if r.returncode != 0 or "opened" not in r.stdout:
        print(f"\nthe session did not open (status {r.returncode}): {r.stderr[-1500:]}")
        return None
    return time.monotonic() - t


def test_a_restarted_robot_rejoins_under_handshake_churn_behind_the_per_source_limit(hosts, tmp_path):
    probe = hosts.run(*_netns(hosts, 0, "iptables", "-L"), check=False)
    if shutil.which("iptables") is None or probe.returncode != 0:
        print(f"\nskipped: iptables unusable here: {probe.stderr.strip()}")
        pytest.skip("iptables unusable (apt-get install -y iptables)")
    port = free_tcp_port()
    team = tmp_path / "team"
    cli = [sys.executable, "-m", "mrta.cli"]
    init = ["secure", "init", str(team), "--scenario", "exp1", "--router-host", hosts.ip[0], "--port", str(port)]
    subprocess.run(cli + init, check=True, capture_output=True, timeout=60)
    for rule in iptables_rules(port):
        hosts.run(*_netns(hosts, 0, "iptables", *rule))
    router = hosts.popen(0, ["router", "--secure", str(team)], tmp_path / "router")
    churn = None
    try:
        deadline = time.monotonic() + READY_GUARD
        while "ready" not in (tmp_path / "router.out").read_text():
            assert router.poll() is None and time.monotonic() < deadline, (tmp_path / "router.err").read_text()
            time.sleep(0.2)
        # the team works before the churn: a first open may fail on a loaded host (the router drops a TLS
        # handshake not done in 3 s, mrta.wire.session.TLS_HANDSHAKE_TIMEOUT_MS), so it may try again
        deadline = time.monotonic() + 300
        while (before := _open_seconds(hosts, team / "r3.json5", 60)) is None:
            assert router.poll() is None and time.monotonic() < deadline, (tmp_path / "router.err").read_text()
        hold = [sys.executable, "-c", HOLD_CODE, hosts.ip[0], str(port), str(HOLD)]
        held = subprocess.run(_netns(hosts, 1, *hold), capture_output=True, text=True, timeout=120).stdout.strip()
        after_hold = _open_seconds(hosts, team / "r3.json5", 60)
        churn = subprocess.Popen(
            _netns(hosts, 1, sys.executable, "-c", CHURN_CODE, hosts.ip[0], str(port), str(CHURN)),
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        time.sleep(CHURN_S)
        limited = _open_seconds(hosts, team / "r3.json5", 60)
        for rule in reversed(iptables_rules(port)):  # the same churn, unfiltered: printed only
            hosts.run(*_netns(hosts, 0, "iptables", rule[0].replace("-A", "-D").replace("-N", "-X"), *rule[1:]))
        time.sleep(CHURN_S)
        unlimited = _open_seconds(hosts, team / "r3.json5", 15)
        print(
            f"\na robot process on h3 opened its session in {before:.3f} s; right after h2 held {held} of {HOLD} "
            f"idle connections and closed them in {after_hold if after_hold is None else round(after_hold, 3)} s; under "
            f"{CHURN} failed TLS handshakes/s from h2 in "
            f"{limited if limited is None else round(limited, 3)} s behind the per-source limit (target 2 s); "
            f"without it {'not within 15 s' if unlimited is None else f'{unlimited:.3f} s'}"
        )
        assert limited is not None and after_hold is not None
    finally:
        for p in (churn, router):
            if p is not None and p.poll() is None:
                p.kill()
                p.wait()
