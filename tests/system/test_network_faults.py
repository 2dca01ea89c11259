"""Network faults, real processes, real time: the router stopped or killed and restarted (loopback), and
three hosts in network namespaces on a bridge (a partition by taking a link down, loss with iptables).

The router tests are scripted faults (`mrta launch --faults FILE`, docs/faults.md; the
`launch_faults` fixture of tests/system/conftest.py) and check the launcher's own figures in
summary.json. The namespace tests build the hosts themselves (root only:
skipped with the reason printed otherwise), run the launcher on host 1 and one agent each on hosts 2
and 3, and measure from the root namespace (the bridge's side) with the launcher's watch
(mrta.launch.faults.Watch) and the agents' exit stats: the same figures (mrta.launch.fault_report).

No time bounds (a loaded 2-core machine stretches every figure; CI must not flake): the tests assert
that each effect happened (robots stopped, dropped, back, commanded again), what the protocol
guarantees exactly (no stale command applied), lower bounds the fault itself sets (a router frozen for
5 s holds everything for about that long), and counts (the other robots allocated K_STEPS times during
a fault). The figures are printed (and in the fault table of `mrta launch exp1 --realtime --faults demo`)
against the design's bounds: the agents' watchdog (3 dt), the allocator's state age limit
(state_max_age = max(0.5 s, 5 dt)), the lease of mrta's zenoh sessions (3 s, mrta.wire.session.TRANSPORT).
"""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest

from mrta.config import FaultSpec
from mrta.launch.fault_report import fault_figures, merge_stats
from mrta.launch.faults import Watch
from mrta.wire.session import TRANSPORT

CLI = [sys.executable, "-m", "mrta.cli"]
DT = 0.033  # exp1's period
WATCHDOG = 3 * DT  # the agents' default
STATE_MAX_AGE = 0.5  # s, the allocator drops a robot from its steps when its newest state is older
LEASE = TRANSPORT["transport/link/tx/lease"] / 1000  # s, mrta's sessions' lease: a link silent for longer is closed
# s, hang guards (not speed bounds): a team's start, a run's end, an agent's exit after Ctrl-C (a team of
# processes starting on a loaded machine takes minutes)
START_GUARD, GRACE = 300.0, 30.0
K_STEPS = 15  # allocations of the robots a fault does not touch, counted during it


def _assert_no_stale_applied(row: dict) -> None:
    """0 stale commands applied: the freshness rule of protocol v2 (issue 8)."""
    assert row["stale_applied"] is not None, "no agent reported its stats"
    assert row["stale_applied"] == 0


def test_router_sigstop_5s_robots_stop_and_no_stale_command_is_applied(launch_faults):
    """The router frozen for 5 s at t = 3 s (robots driving): every robot at zero velocity (by its
    watchdog: printed against it); after the SIGCONT the team is whole again (printed against a lease: the
    clients' links expired after the 3 s lease and reconnect), and what the router queued meanwhile moves no
    robot (0 stale applied)."""
    summary = launch_faults('[[faults]]\nt = 3.0\nprocess = "router"\naction = "stop"\nduration = 5.0\n', 420)
    (row,) = summary["faults"]
    print(
        f"router SIGSTOP 5 s: every robot stopped after {row['stop']} s (watchdog {WATCHDOG:.3f} s), "
        f"the team whole again {row['recover']} s after the SIGCONT (lease {LEASE:.0f} s)"
    )
    assert row["performed"] and set(summary["faults_agents_reporting"]) == {"r1", "r2", "r3", "r4"}
    assert row["stop"] is not None and set(row["stop_by_robot"]) == {"r1", "r2", "r3", "r4"}, row
    assert row["recover"] is not None, row
    assert row["stall"] >= 4.5  # the router really held everything for its 5 s (less what was in flight)
    _assert_no_stale_applied(row)


def test_router_kill9_and_restart_on_its_port_the_team_resumes(launch_faults):
    """kill -9 of the router at t = 3 s, started again at once on the same port: every robot stops
    (its allocator's token goes: it forgets its commands; else its watchdog), every robot is back in an
    allocation and commanded again (the clients reconnect by themselves: printed against a lease), and
    the run ends normally: the allocator's own summary is there."""
    summary = launch_faults('[[faults]]\nt = 3.0\nprocess = "router"\naction = "restart"\n', 300)
    (row,) = summary["faults"]
    print(
        f"router kill -9 and restart: every robot stopped after {row['stop']} s, the team resumed "
        f"{row['recover']} s after the kill (issue 8: 4.1 s; lease {LEASE:.0f} s)"
    )
    assert row["performed"] and row["stop"] is not None and set(row["stop_by_robot"]) == {"r1", "r2", "r3", "r4"}, row
    assert row["recover"] is not None, row
    assert summary["allocator_events"]["robots_joined"] >= 8  # everyone joined twice
    _assert_no_stale_applied(row)


# --- three hosts in network namespaces (the `hosts` fixture: tests/system/conftest.py) ------------------


def _team(h, tmp_path: Path, steps: int):
    """exp1 across the hosts: the launcher (router, allocator, r1, r2) on h1, r3 on h2, r4 on h3; the
    watch in the root namespace. Returns (launcher, {robot: agent}, watch)."""
    ep = f"tcp/{h.ip[0]}:7447"
    insecure = ["--insecure"] if "--insecure" in h.run(*CLI, "launch", "--help").stdout else []
    launcher = h.popen(
        0,
        [
            "launch",
            "exp1",
            "--grace",
            "30",
            "--mode",
            "baseline",
            "--realtime",
            "--viewer",
            "none",
            "--steps",
            str(steps),
            "--out",
            str(tmp_path / "out"),
            "--listen",
            ep,
            "--skip-agent",
            "r3",
            "--skip-agent",
            "r4",
            *insecure,
        ],
        tmp_path / "launch",
    )
    agents: dict = {}
    watch = None
    try:
        deadline = time.monotonic() + START_GUARD
        while True:  # the router listens once the launcher logs it
            try:
                watch = Watch([ep], "default", ["r1", "r2", "r3", "r4"], realtime=True)
                break
            except Exception:
                assert launcher.poll() is None and time.monotonic() < deadline, _tail(tmp_path / "launch")
                time.sleep(0.5)
        agents = {
            r: h.popen(host, ["agent", "--id", r, "--scenario", "exp1", "--realtime", "--connect", ep], tmp_path / r)
            for r, host in (("r3", 1), ("r4", 2))
        }
        while watch.t0 is None:  # the allocator's first step: the whole team is there
            assert launcher.poll() is None and time.monotonic() < deadline, _tail(tmp_path / "launch")
            time.sleep(0.1)
    except BaseException:  # none of them outlives a failed start (one left in a namespace would keep it)
        _kill([launcher, *agents.values()])
        if watch is not None:
            watch.close()
        raise
    return launcher, agents, watch


def _kill(procs) -> None:
    for p in procs:
        if p.poll() is None:
            p.kill()
            p.wait()


def _tail(log: Path) -> str:
    return Path(f"{log}.err").read_text(errors="replace")[-3000:]


def _finish(launcher, agents, watch, tmp_path: Path) -> dict:
    """Wait for the run's end; the agents' exit stats (robot -> stats)."""
    try:
        launcher.wait(timeout=START_GUARD)
        stats = []
        for r, p in agents.items():
            p.send_signal(2)
            p.wait(timeout=GRACE)
            out = Path(f"{tmp_path / r}.out").read_text()
            stats += [json.loads(ln[6:]) for ln in out.splitlines() if ln.startswith("stats {")]
        assert launcher.returncode == 0, _tail(tmp_path / "launch")
        return merge_stats(stats)
    finally:
        _kill([launcher, *agents.values()])
        watch.close()


def _allocated(watch: Watch, robots, since: float, until: float) -> list:
    """The receipt times of the allocations naming all of `robots`, received in [since, until]."""
    return [rx for rx, rs, _ in watch.snapshot().allocs if since <= rx <= until and set(robots) <= set(rs)]


def _cmd_gap(times: list) -> float:
    """The longest gap between those allocations (printed, not asserted)."""
    return max((b - a for a, b in zip(times, times[1:])), default=float("inf"))


def test_partition_of_one_host_stops_its_robot_drops_it_and_it_rejoins(hosts, tmp_path):
    """h3's link down for 3 s at run time ~3 s (robots driving), then up. Asserted (as the fault report
    measures a stop of r4): r4 at zero velocity (its own exit stats; printed against its watchdog); the
    allocator steps without it (printed against its state age limit); r4 back in an allocation after the
    link is up (printed against a lease); the robots on the other hosts keep being allocated (K_STEPS
    allocations of them during the partition: nothing on the partitioned host blocks them)."""
    launcher, agents, watch = _team(hosts, tmp_path, steps=360)
    time.sleep(max(0.0, watch.t0 + 3.0 - time.monotonic()))
    at = time.monotonic()
    hosts.link(2, "down")
    time.sleep(3.0)
    end = time.monotonic()
    hosts.link(2, "up")
    stats = _finish(launcher, agents, watch, tmp_path)
    row = fault_figures(
        FaultSpec(at - watch.t0, "r4", "stop", end - at),
        at,
        end,
        time.monotonic(),
        watch.snapshot(),
        stats,
        ["r1", "r2", "r3"],
        True,
    )
    r4_stop = next((s - at for s in stats["r4"]["stops_at"] if s >= at), None)
    # at zero velocity during the partition: it stopped in it, or it had stopped before and not resumed
    before = [(s, "stop") for s in stats["r4"]["stops_at"] if s < at] + [
        (s, "resume") for s in stats["r4"]["resumes_at"] if s < at
    ]
    stopped_during = (r4_stop is not None and r4_stop <= end - at) or (bool(before) and max(before)[1] == "stop")
    others = _allocated(watch, ["r1", "r2", "r3"], at, end)
    rest = _cmd_gap(_allocated(watch, ["r1", "r2", "r3"], at - 0.5, end + 2.0))
    print(
        f"\npartition of h3 for {end - at:.1f} s: r4 stopped after {r4_stop} s; dropped after "
        f"{row['drop']} s; rejoined {row['recover']} s after the link was up; re-assigned "
        f"{row['reassign']}; largest allocation gap of the others {rest:.3f} s; stale applied "
        f"{row['stale_applied']}"
    )
    print(f"bounds of the design (not asserted): stop {WATCHDOG:.3f} s, drop {STATE_MAX_AGE} s, back {LEASE:.0f} s")
    assert stopped_during, (r4_stop, sorted(before)[-3:])
    assert row["drop"] is not None
    assert row["recover"] is not None
    assert len(others) >= K_STEPS, len(others)
    _assert_no_stale_applied(row)


def test_loss_on_one_host_the_team_keeps_running(hosts, tmp_path):
    """30 % random loss both ways on h3 for 4 s (iptables statistic match, inside h3): TCP retransmits,
    so r4 gets commands late and its watchdog may stop it meanwhile; the robots on the other hosts keep
    being allocated (K_STEPS allocations of them during the loss; the largest gap printed), r4 is in the
    allocations again after the loss (printed against a lease), and no late command is applied as fresh."""
    probe = hosts.run("ip", "netns", "exec", hosts.ns[2], "iptables", "-L", check=False)
    if shutil.which("iptables") is None or probe.returncode != 0:
        print(f"\nskipped: iptables unusable here: {probe.stderr.strip()}")
        pytest.skip("iptables unusable (apt-get install -y iptables)")
    launcher, agents, watch = _team(hosts, tmp_path, steps=360)
    time.sleep(max(0.0, watch.t0 + 3.0 - time.monotonic()))
    rules = [
        [chain, "-m", "statistic", "--mode", "random", "--probability", "0.3", "-j", "DROP"]
        for chain in ("INPUT", "OUTPUT")
    ]
    at = time.monotonic()
    for rule in rules:
        hosts.run("ip", "netns", "exec", hosts.ns[2], "iptables", "-A", *rule)
    time.sleep(4.0)
    for rule in rules:
        hosts.run("ip", "netns", "exec", hosts.ns[2], "iptables", "-D", *rule)
    end = time.monotonic()
    stats = _finish(launcher, agents, watch, tmp_path)
    row = fault_figures(
        FaultSpec(at - watch.t0, "r4", "stop", end - at),
        at,
        end,
        time.monotonic(),
        watch.snapshot(),
        stats,
        ["r1", "r2", "r3"],
        True,
    )
    others = _allocated(watch, ["r1", "r2", "r3"], at, end)
    rest = _cmd_gap(_allocated(watch, ["r1", "r2", "r3"], at - 0.5, end + 2.0))
    stops = [s - at for s in stats["r4"]["stops_at"] if at <= s <= end]
    print(
        f"\n30 % loss on h3 for {end - at:.1f} s: r4 stopped {len(stops)} times by its watchdog; dropped after "
        f"{row['drop']}; back {row['recover']} s after the loss; largest allocation gap of the others "
        f"{rest:.3f} s; stale applied {row['stale_applied']}"
    )
    assert len(others) >= K_STEPS, len(others)
    assert row["recover"] is not None
    _assert_no_stale_applied(row)


def test_hosts_are_removed_whole_even_with_a_process_left_in_one(hosts):
    """A test that fails midway can leave a process in a namespace, which keeps it (and its veth's root end)
    alive after `ip netns del`: down() kills it first, so nothing is left for a later Hosts to collide with."""
    stray = subprocess.Popen(["ip", "netns", "exec", hosts.ns[1], "sleep", "600"])
    deadline = time.monotonic() + 120
    while not hosts.run("ip", "netns", "pids", hosts.ns[1]).stdout.split():  # it is in the namespace
        assert stray.poll() is None and time.monotonic() < deadline
        time.sleep(0.05)
    hosts.down()
    assert stray.wait(timeout=GRACE) == -9 and hosts.left() == []
