"""Fixtures of the system tests: the paper's two experiments, a launch with scripted faults (docs/faults.md), the
difference of two traces."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from mrta.run.trace import load_trace

NETNS_ENV = dict(os.environ, OPENBLAS_NUM_THREADS="1", MPLBACKEND="Agg", PYTHONUNBUFFERED="1")  # the netns children
NETNS_CLI = [sys.executable, "-m", "mrta.cli"]


@pytest.fixture
def launch_faults(mrta_child, tmp_path, grace):
    """launch_faults(faults_toml, steps, *extra, scenario="exp1", timeout=600) -> summary.json as a dict.

    `mrta launch SCENARIO --mode baseline --realtime --viewer none --steps N --faults FILE` (extra
    arguments last: `--mode robust` overrides); asserts it exits 0 without a traceback and prints
    its fault table. The figures are in summary["faults"], one dict per fault.
    """

    def run(faults: str, steps: int, *extra: str, scenario: str = "exp1", timeout: float = 600.0) -> dict:
        plan, out = tmp_path / "faults.toml", tmp_path / "out"
        plan.write_text(faults, encoding="utf-8")
        launch = mrta_child(
            [
                "launch",
                scenario,
                "--mode",
                "baseline",
                "--realtime",
                "--viewer",
                "none",
                "--steps",
                str(steps),
                "--out",
                str(out),
                "--faults",
                str(plan),
                "--grace",
                str(grace),
                *extra,
            ],
            "launch",
        )
        try:
            rc = launch.proc.wait(timeout)
            launch.close()
        except subprocess.TimeoutExpired:  # a hung run: what the launcher said is the failure's message
            rc = None
        assert rc == 0 and "Traceback" not in launch.stderr, launch.stderr[-3000:]
        text = "".join(launch.out)
        print("\n" + text[text.find("faults (") :])
        return json.loads((out / "summary.json").read_text())

    return run


def _max_trace_diff(got: dict, ref: dict) -> float:
    """The largest difference over every numeric column of two traces (text columns must be equal)."""
    import numpy as np

    assert len(got["step"]) == len(ref["step"])
    worst = 0.0
    for col, v in ref.items():
        if col.startswith("_"):
            continue
        if v.dtype == object:
            assert np.array_equal(v, got[col]), col
        elif len(v):
            worst = max(worst, float(np.max(np.abs(v.astype(float) - got[col].astype(float)))))
    return worst


@pytest.fixture(scope="session")
def max_trace_diff():
    """max_trace_diff(got, ref) -> the largest numeric difference of two loaded traces; text columns equal."""
    return _max_trace_diff


@pytest.fixture(scope="session")
def paper_runs(tmp_path_factory):
    """`mrta run exp1|exp2 --mode both`, once per session: {(exp, mode): (trace, summary, dir), (exp, "dir"): dir}.

    Both experiments at once (one process each: two cores; the runs are deterministic, so running them
    side by side changes nothing but the wall time)."""
    out = tmp_path_factory.mktemp("experiments")
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1", MPLBACKEND="Agg")
    result = {}
    procs = {}
    for exp in ("exp1", "exp2"):  # output to files: a full pipe would stall a run
        with open(out / f"{exp}.out", "w") as fo, open(out / f"{exp}.err", "w") as fe:
            procs[exp] = subprocess.Popen(
                [sys.executable, "-m", "mrta.cli", "run", exp, "--mode", "both", "--out", str(out / exp)],
                stdout=fo,
                stderr=fe,
                env=env,
            )
    try:
        for p in procs.values():
            p.wait(timeout=1200)
    finally:
        for p in procs.values():
            if p.poll() is None:
                p.kill()
                p.wait()
    for exp, p in procs.items():
        stdout, stderr = ((out / f"{exp}.{k}").read_text() for k in ("out", "err"))
        assert p.returncode == 0, stderr[-3000:]
        assert "E_sum final" in stdout  # the summary table
        for mode in ("robust", "baseline"):
            d = out / exp / mode
            result[exp, mode] = (load_trace(d / "trace.csv"), json.loads((d / "summary.json").read_text()), d)
        result[exp, "dir"] = out / exp
    return result


# --- hosts in network namespaces (root only) ------------------------------------------------------------


def netns_run(*cmd: str, check: bool = True) -> subprocess.CompletedProcess:
    r = subprocess.run(list(cmd), capture_output=True, text=True, timeout=120)  # a hang guard: `ip` on a loaded host
    if check and r.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)}: {r.stderr.strip()}")
    return r


NETNS_LOCK = "/tmp/mrta-netns.lock"  # held while a test picks its names and /24 and makes them (two runs at once)


class Hosts:
    """Three namespaces h1..h3 with one veth each on a bridge in the root namespace (which gets .254, so
    this test can watch). The names carry the pid and a count, and the /24 is one no interface has: a parallel
    run, an earlier test of this run, or the leftovers of a killed run (a namespace a stray process kept
    alive, its veth still in the root namespace) do not collide with them."""

    made_here = 0  # Hosts made by this process: part of the names

    def __init__(self):
        Hosts.made_here += 1
        self.tag = tag = f"{os.getpid() % 100000}{Hosts.made_here % 10}"
        self.ns = [f"mrtaf{tag}h{i}" for i in (1, 2, 3)]
        self.veth = [f"mf{tag}v{i}" for i in (1, 2, 3)]
        self.bridge = f"mf{tag}br"
        self.net = ""
        self.ip: list = []
        self.made: list = []

    run = staticmethod(netns_run)

    def _free_net(self) -> str:
        used = netns_run("ip", "-4", "-o", "addr", "show").stdout
        start = int(self.tag) % 12500
        for k in range(12500):
            i = (start + k) % 12500
            net = f"10.{200 + i // 250}.{i % 250}"
            if f" {net}." not in used:
                return net
        raise RuntimeError("no free 10.200-249.x.0/24 for the test's bridge")

    def up(self) -> None:
        import fcntl

        with open(NETNS_LOCK, "w") as lock:
            fcntl.flock(lock, fcntl.LOCK_EX)
            self.net = self._free_net()
            self.ip = [f"{self.net}.{i}" for i in (1, 2, 3)]
            netns_run("ip", "link", "add", self.bridge, "type", "bridge")
            self.made.append(("link", self.bridge))
            netns_run("ip", "addr", "add", f"{self.net}.254/24", "dev", self.bridge)
        netns_run("ip", "link", "set", self.bridge, "up")
        for ns, veth, ip in zip(self.ns, self.veth, self.ip):
            netns_run("ip", "netns", "add", ns)
            self.made.append(("netns", ns))
            netns_run("ip", "link", "add", veth, "type", "veth", "peer", "name", "eth0", "netns", ns)
            self.made.append(("link", veth))
            netns_run("ip", "link", "set", veth, "master", self.bridge, "up")
            netns_run("ip", "-n", ns, "addr", "add", f"{ip}/24", "dev", "eth0")
            netns_run("ip", "-n", ns, "link", "set", "eth0", "up")
            netns_run("ip", "-n", ns, "link", "set", "lo", "up")

    def down(self) -> None:
        """Every process still in a namespace killed first (a test that failed midway): a live process keeps
        its namespace, and so the veth's root end, after `ip netns del`."""
        for kind, name in self.made:
            if kind == "netns":
                for pid in netns_run("ip", "netns", "pids", name, check=False).stdout.split():
                    try:
                        os.kill(int(pid), 9)
                    except (ProcessLookupError, ValueError):
                        pass
        for kind, name in reversed(self.made):
            netns_run("ip", kind, "del", name, check=False)
        self.made.clear()

    def left(self) -> list:
        """What of this Hosts still exists (after down(): nothing)."""
        links = netns_run("ip", "-o", "link", "show").stdout
        names = netns_run("ip", "netns", "list").stdout.split()
        return [n for n in self.ns if n in names] + [
            v for v in [*self.veth, self.bridge] if f" {v}:" in links or f" {v}@" in links
        ]

    def link(self, host: int, state: str) -> None:
        netns_run("ip", "link", "set", self.veth[host], state)

    def popen(self, host: int, args: list, log: Path) -> subprocess.Popen:
        """`mrta <args>` on host `host`; its stdout in log + ".out", its stderr in log + ".err" (files: a full
        pipe would block it)."""
        with open(f"{log}.out", "w") as out, open(f"{log}.err", "w") as err:
            return subprocess.Popen(
                ["ip", "netns", "exec", self.ns[host]] + NETNS_CLI + args,
                stdout=out,
                stderr=err,
                text=True,
                env=NETNS_ENV,
                stdin=subprocess.DEVNULL,
            )


@pytest.fixture
def hosts():
    if os.geteuid() != 0 or shutil.which("ip") is None:
        pytest.skip("network namespaces need root and iproute2 (`ip`)")
    h = Hosts()
    probe = netns_run("ip", "netns", "add", h.ns[0], check=False)
    if probe.returncode != 0:
        print(f"\nskipped: `ip netns add` failed: {probe.stderr.strip()}")
        pytest.skip(f"`ip netns add` failed: {probe.stderr.strip()}")
    netns_run("ip", "netns", "del", h.ns[0], check=False)
    try:
        h.up()
        yield h
    finally:
        h.down()
    assert h.left() == []
