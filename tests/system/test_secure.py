"""The secured team end to end: `mrta launch --secure`, attackers connected, robots on other hosts.

- a lock-step secured exp1 run writes the embedded run's trace (to 1e-9, as the
  plain launch does), and the same run with attackers connected (the viewer's
  identity and r2's, putting valid commands, states, Psi and forged liveliness
  tokens on every key they can name, the whole run long) writes a trace
  identical to the run without them: max difference 0;
- `mrta launch --secure`: the launcher listens on no plaintext port (a plain
  zenoh client is refused on every port it listens on, loopback included),
  and Ctrl-C ends every process (the launcher with status 130), none killed (no time bound: a
  hang guard of HANG_GUARD s only);
- robots on two other hosts: docs/deploy.md's secured block, run as written in
  three network namespaces (alloc-host 10.0.0.1, robot3 10.0.0.2, robot4
  10.0.0.3, on a bridge), each host with only its own files; the test adds
  `--viewer none --steps N --out DIR` to the launch and replaces `scp` by a
  copy. Skipped, with the reason printed, where namespaces cannot be made.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import signal
import subprocess
import sys
import threading
import time
from dataclasses import replace
from pathlib import Path

import pytest
from kit import deploy_block

from mrta.config import load_scenario
from mrta.run.embedded import run_embedded
from mrta.run.trace import load_trace
from mrta.wire import Command, Keys, Psi, RobotState, encode

ROOT = Path(__file__).resolve().parents[2]
ENV = dict(
    os.environ,
    OPENBLAS_NUM_THREADS="1",
    MPLBACKEND="Agg",
    PYTHONUNBUFFERED="1",
    PYTHONPATH=os.pathsep.join([str(ROOT)] + [p for p in os.environ.get("PYTHONPATH", "").split(os.pathsep) if p]),
)
CLI = [sys.executable, "-m", "mrta.cli"]
STEPS = 150
# s a process has to exit after a signal (and the launcher's --grace for its children): a hang guard, not a
# speed bound (quiet ~0.3 s, several s at load 14); the tests assert a clean exit, status 0, nobody killed.
HANG_GUARD = 30.0
KEYS = Keys("default")


class Proc:
    """A `mrta` child (optionally under a prefix such as `ip netns exec NS`), its output kept."""

    def __init__(self, argv, name, cwd=None, prefix=()):
        self.name = name
        self.p = subprocess.Popen(
            list(prefix) + argv,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            env=ENV,
            cwd=cwd,
            stdin=subprocess.DEVNULL,
        )
        self.out: list = []
        self.err: list = []
        for stream, lines in ((self.p.stdout, self.out), (self.p.stderr, self.err)):
            threading.Thread(target=lambda s=stream, ls=lines: ls.extend(s), daemon=True).start()

    def wait_for(self, text: str, timeout: float = 180.0) -> None:
        deadline = time.monotonic() + timeout
        while not any(text in line for line in self.out):
            assert self.p.poll() is None, f"{self.name} exited {self.p.returncode}: {''.join(self.err)[-3000:]}"
            assert time.monotonic() < deadline, f"{self.name}: no {text!r} within {timeout} s"
            time.sleep(0.05)

    def stop(self, sig=signal.SIGINT, timeout: float = 2 * HANG_GUARD) -> float:
        t0 = time.monotonic()
        if self.p.poll() is None:
            self.p.send_signal(sig)
        try:
            self.p.wait(timeout)
        except subprocess.TimeoutExpired:
            self.p.kill()
            self.p.wait()
            pytest.fail(f"{self.name} still running {timeout} s after {sig!r}")
        return time.monotonic() - t0


@pytest.fixture(scope="module")
def team(tmp_path_factory):
    d = tmp_path_factory.mktemp("secure") / "team"
    r = subprocess.run(
        CLI + ["secure", "init", str(d), "--scenario", "exp1"], capture_output=True, text=True, env=ENV, timeout=60
    )
    assert r.returncode == 0, r.stderr
    return d


class Attacker:
    """Sessions with the viewer's and r2's identities putting everything they should not, until stopped."""

    def __init__(self, team: Path, ep: str):
        import zenoh

        from mrta.wire.session import zenoh_config

        self.sessions = {
            n: zenoh.open(zenoh_config(None, [ep], (), str(team / f"{n}.json5"))) for n in ("viewer", "r2")
        }
        self.tokens = [
            self.sessions["viewer"].liveliness().declare_token(KEYS.alive("agent", "r1", "f4ke")),
            self.sessions["viewer"].liveliness().declare_token(KEYS.alive("learner", "learner", "f4ke")),
            self.sessions["r2"].liveliness().declare_token(KEYS.alive("agent", "r1", "f4ke")),
        ]
        self.stop = threading.Event()
        self.puts = 0
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _run(self) -> None:
        state = RobotState("r1", 0, 0, 0.0, "unicycle", (0.9, 0.9, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0))
        psi = Psi("r1", 0, 0, (0.9, 0.9, 0.0), ((0.1, 0.1, 0.1),) * 8, 99, 1000)
        k = 0
        while not self.stop.wait(0.005):
            k += 1
            cmd = encode(Command("r1", k % 400, (0.2, 1.0), "f4ke", 10**9 + k, 10**9 + k, 0.0))
            for who in ("viewer", "r2"):
                s = self.sessions[who]
                s.put(KEYS.cmd("r1"), cmd)
                s.put(KEYS.cmd("r3"), encode(Command("r3", k % 400, (0.2, -1.0), "f4ke", 10**9 + k, 10**9 + k, 0.0)))
                s.put(KEYS.state("r1"), encode(replace(state, step=k % 400, seq=k)))
                s.put(KEYS.heartbeat("r1"), b"\x80")
                s.put(KEYS.psi("r1"), encode(replace(psi, step=k % 400, answers=k)))
                self.puts += 5

    def close(self) -> None:
        self.stop.set()
        self.thread.join(2)
        for s in self.sessions.values():
            s.close()


def test_a_lockstep_run_with_an_attacker_connected_has_the_same_trace(team, tmp_path, max_trace_diff):
    from mrta.wire.session import free_tcp_port

    ref = run_embedded(replace(load_scenario("exp1"), duration=STEPS * load_scenario("exp1").dt), "robust", 0)
    traces = {}
    for attacked in (False, True):
        ep = f"tls/127.0.0.1:{free_tcp_port()}"
        out = tmp_path / ("attacked" if attacked else "clean")
        launch = Proc(
            CLI
            + [
                "launch",
                "exp1",
                "--secure",
                str(team),
                "--listen",
                ep,
                "--viewer",
                "none",
                "--steps",
                str(STEPS),
                "--out",
                str(out),
                "--grace",
                str(HANG_GUARD),
            ],
            "launch",
        )
        attacker = None
        try:
            if attacked:
                launch.wait_for("ready")  # a child is connected: the router is up
                attacker = Attacker(team, ep)
            assert launch.p.wait(300) == 0, "".join(launch.err)[-4000:]
        finally:
            if attacker is not None:
                attacker.close()
            launch.stop()
        if attacked:
            assert attacker.puts > 1000, attacker.puts  # it was attacking the whole run
        summary = json.loads((out / "summary.json").read_text())  # (the exit times: the Ctrl-C test below)
        assert summary["steps"] == STEPS and summary["allocator_events"]["dropped"] == {}, summary
        traces[attacked] = load_trace(out / "trace.csv")
    assert max_trace_diff(traces[False], ref.trace.arrays()) <= 1e-9  # secured = the embedded run
    worst = max_trace_diff(traces[True], traces[False])
    print(f"attacked vs clean secured run: max difference {worst}")
    assert worst == 0.0


def _children(pid: int) -> list:
    out = []
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                if int((d / "stat").read_text().rsplit(")", 1)[1].split()[1]) == pid:
                    out.append(int(d.name))
            except (OSError, ValueError, IndexError):
                continue
    return out


def _listening_ports(pid: int) -> set:
    """TCP ports process `pid` listens on (its socket inodes matched in /proc/net/tcp{,6})."""
    inodes = set()
    for fd in Path(f"/proc/{pid}/fd").iterdir():
        try:
            m = re.fullmatch(r"socket:\[(\d+)\]", os.readlink(fd))
        except OSError:
            continue
        if m:
            inodes.add(m.group(1))
    ports = set()
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        for line in Path(table).read_text().splitlines()[1:]:
            f = line.split()
            if f[3] == "0A" and f[9] in inodes:  # LISTEN
                ports.add(int(f[1].rsplit(":", 1)[1], 16))
    return ports


@pytest.mark.skipif(not Path("/proc/self/fd").exists(), reason="needs /proc")
def test_launch_secure_has_no_plaintext_listener_and_ctrl_c_ends_everything_with_status_0(team, tmp_path):
    import zenoh

    from mrta.wire.session import zenoh_config

    launch = Proc(
        CLI
        + [
            "launch",
            "exp1",
            "--secure",
            str(team),
            "--viewer",
            "none",
            "--out",
            str(tmp_path),
            "--grace",
            str(HANG_GUARD),
        ],
        "launch",
    )
    try:
        launch.wait_for("allocator ready")
        time.sleep(2.0)  # some steps
        ports = _listening_ports(launch.p.pid)
        assert ports, "the launcher's router listens nowhere?"
        for port in ports:
            with pytest.raises(zenoh.ZError):
                zenoh.open(zenoh_config("client", [f"tcp/127.0.0.1:{port}"])).close()
        kids = _children(launch.p.pid)
        assert len(kids) == 6  # learner, 4 agents, allocator
        took = launch.stop(signal.SIGINT)
    finally:
        if launch.p.poll() is None:
            launch.stop(signal.SIGKILL)
    err = "".join(launch.err)
    assert launch.p.returncode == 130, err[-3000:]  # Ctrl-C's status; its children stopped cleanly (below)
    print(f"launcher exited {took:.2f} s after SIGINT")
    assert "killed" not in err and "exited with status" not in err, err[-3000:]
    assert [k for k in kids if Path(f"/proc/{k}").exists()] == []
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["interrupted"] is True and summary["steps"] > 0


# --- robots on two other hosts (network namespaces) -----------------------------------------------


class Hosts:
    """Network namespaces on one bridge, one per host of a doc block; removed on close."""

    def __init__(self, addrs: dict):
        tag = str(os.getpid())[-6:]
        self.ns = {h: f"mrta{tag}{i}" for i, h in enumerate(addrs)}
        self.made: list = []
        first = next(iter(addrs))
        self._ip("netns", "add", self.ns[first])
        self.made.append(self.ns[first])
        br = f"mb{tag}"
        self._ip("-n", self.ns[first], "link", "add", br, "type", "bridge")
        self._ip("-n", self.ns[first], "link", "set", br, "up")
        self._ip("-n", self.ns[first], "addr", "add", f"{addrs[first]}/24", "dev", br)
        for i, (h, a) in enumerate(addrs.items()):
            ns = self.ns[h]
            if h != first:
                self._ip("netns", "add", ns)
                self.made.append(ns)
                v, p = f"mv{tag}{i}", f"mp{tag}{i}"
                self._ip("link", "add", v, "netns", ns, "type", "veth", "peer", "name", p, "netns", self.ns[first])
                self._ip("-n", self.ns[first], "link", "set", p, "master", br, "up")
                self._ip("-n", ns, "addr", "add", f"{a}/24", "dev", v)
                self._ip("-n", ns, "link", "set", v, "up")
            self._ip("-n", ns, "link", "set", "lo", "up")

    @staticmethod
    def _ip(*args):
        r = subprocess.run(["ip", *args], capture_output=True, text=True, timeout=30)
        if r.returncode != 0:
            raise OSError(f"ip {' '.join(args)}: {r.stderr.strip()}")

    def prefix(self, host: str) -> list:
        return ["ip", "netns", "exec", self.ns[host]]

    def close(self) -> None:
        """Every process still in a namespace killed first (a launcher killed on a failure leaves its children
        there, running on), then the namespaces."""
        for ns in self.made:
            pids = subprocess.run(["ip", "netns", "pids", ns], capture_output=True, text=True, timeout=30).stdout
            for pid in pids.split():
                try:
                    os.kill(int(pid), signal.SIGKILL)
                except (ProcessLookupError, ValueError):
                    pass
        for ns in reversed(self.made):
            subprocess.run(["ip", "netns", "del", ns], capture_output=True, timeout=30)


@pytest.fixture
def hosts():
    block = deploy_block(ROOT / "docs" / "deploy.md", "secured-robots-on-two-hosts")
    addrs = dict.fromkeys(h for h, _, _ in block)
    for h, a, _ in block:
        addrs[h] = a
    if shutil.which("ip") is None:
        pytest.skip("no `ip` command: network namespaces cannot be made here")
    try:
        made = Hosts(addrs)
    except OSError as exc:
        print(f"skipped: network namespaces not available: {exc}")
        pytest.skip(f"network namespaces not available here: {exc}")
    try:
        yield made, block
    finally:
        made.close()


def test_secured_exp1_with_robots_on_two_other_hosts_from_the_deploy_guide(hosts, tmp_path, max_trace_diff):
    """docs/deploy.md's block as written, in namespaces: the trace is the embedded run's."""
    ns, block = hosts
    dirs = {h: tmp_path / h for h in ns.ns}
    for d in dirs.values():
        d.mkdir()
    procs: list = []
    out = tmp_path / "out"
    try:
        for host, _, cmd in block:
            argv = cmd.split()
            if argv[0] == "scp":  # scp team/r3.json5 robot3:team/  -> a copy into that host's directory
                target_host, target_dir = argv[2].split(":")
                (dirs[target_host] / target_dir).mkdir(parents=True, exist_ok=True)
                shutil.copy(dirs[host] / argv[1], dirs[target_host] / target_dir)
                continue
            assert argv[0] == "mrta", cmd
            command = argv[1]
            argv = CLI + argv[1:]
            if command == "secure":
                r = subprocess.run(
                    ns.prefix(host) + argv, cwd=dirs[host], env=ENV, capture_output=True, text=True, timeout=60
                )
                assert r.returncode == 0, r.stderr
                continue
            if command == "launch":
                argv += ["--grace", str(HANG_GUARD), "--viewer", "none", "--steps", str(STEPS), "--out", str(out)]
            p = Proc(argv, f"{host}: {cmd}", cwd=dirs[host], prefix=ns.prefix(host))
            procs.append(p)
            p.wait_for("ready")  # the launch: its first child is connected, so its router is up
        for h in ("robot3", "robot4"):  # each robot host holds its own identity only
            assert sorted(f.name for f in (dirs[h] / "team").iterdir()) == [f"r{h[-1]}.json5"]
        launch = procs[0]
        assert launch.p.wait(300) == 0, "".join(launch.err)[-4000:]
        for p in procs[1:]:  # remote agents keep running after the run...
            assert p.p.poll() is None, "".join(p.err)[-2000:]
            p.stop(signal.SIGINT)
            assert p.p.returncode == 130  # ...until Ctrl-C
    finally:
        for p in procs:
            if p.p.poll() is None:
                p.stop(signal.SIGKILL)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["steps"] == STEPS and summary["allocator_events"]["dropped"] == {}
    ref = run_embedded(replace(load_scenario("exp1"), duration=STEPS * load_scenario("exp1").dt), "robust", 0)
    assert max_trace_diff(load_trace(out / "trace.csv"), ref.trace.arrays()) <= 1e-9
