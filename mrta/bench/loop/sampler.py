"""The loop benchmark's CPU and memory sampler (Linux /proc): machine load, each role's CPU, RSS."""

from __future__ import annotations

import os
import threading
import time


def _proc_jiffies(pid: int) -> int | None:
    try:
        with open(f"/proc/{pid}/stat", encoding="ascii") as fh:
            fields = fh.read().rsplit(")", 1)[1].split()
        return int(fields[11]) + int(fields[12])  # utime + stime (fields 14, 15)
    except (OSError, IndexError, ValueError):
        return None


def proc_rss_mb(pid: int) -> float:
    try:
        with open(f"/proc/{pid}/statm", encoding="ascii") as fh:
            return int(fh.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20
    except (OSError, IndexError, ValueError):
        return 0.0


def proc_status_mb(pid: int, field: str) -> float | None:
    """A memory field of /proc/PID/status in MB (VmRSS: resident now, VmHWM: its peak), None if unreadable."""
    try:
        with open(f"/proc/{pid}/status", encoding="ascii") as fh:
            for line in fh:
                if line.startswith(field + ":"):
                    return int(line.split()[1]) / 1024
    except (OSError, IndexError, ValueError):
        pass
    return None


def proc_rollup_mb(pid: int) -> dict:
    """{"pss": ..., "private": ...} in MB from /proc/PID/smaps_rollup ({} if unreadable).

    VmRSS counts every resident page a process maps, the shared libraries' too (zenoh's alone is ~18 MB),
    which are the same physical pages in every process; PSS splits shared pages among the processes mapping
    them (a team's memory is the sum), and private is what the process alone holds."""
    out = {"pss": 0.0, "private": 0.0}
    try:
        with open(f"/proc/{pid}/smaps_rollup", encoding="ascii") as fh:
            for line in fh:
                key, _, rest = line.partition(":")
                if key == "Pss":
                    out["pss"] += int(rest.split()[0]) / 1024
                elif key in ("Private_Clean", "Private_Dirty"):
                    out["private"] += int(rest.split()[0]) / 1024
    except (OSError, IndexError, ValueError):
        return {}
    return out


def _cpu_times() -> tuple[int, int, int] | None:
    """(busy, total, steal) jiffies of all cores from /proc/stat (steal: taken by the hypervisor, counted busy)."""
    try:
        with open("/proc/stat", encoding="ascii") as fh:
            v = [int(x) for x in fh.readline().split()[1:]]
    except (OSError, ValueError):
        return None
    idle = v[3] + (v[4] if len(v) > 4 else 0)
    total = sum(v[:8])
    return total - idle, total, (v[7] if len(v) > 7 else 0)


def mem_available_mb() -> float | None:
    try:
        with open("/proc/meminfo", encoding="ascii") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) / 1024
    except (OSError, ValueError):
        pass
    return None


class Sampler:
    """Every `period` s: machine busy/total jiffies, each watched pid's CPU jiffies, RSS and MemAvailable."""

    def __init__(self, pids: dict, period: float = 0.25):
        self.pids = pids  # role -> [pid]
        self.period = period
        self.samples: list = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="cpu-sampler", daemon=True)
        self._thread.start()

    def _sample(self) -> None:
        per = {role: [_proc_jiffies(p) for p in pids] for role, pids in self.pids.items()}
        rss = sum(proc_rss_mb(p) for pids in self.pids.values() for p in pids)
        self.samples.append((time.monotonic(), _cpu_times(), per, rss, mem_available_mb()))

    def _run(self) -> None:
        while not self._stop.is_set():
            self._sample()
            self._stop.wait(self.period)

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)

    def window(self, t0: float, t1: float) -> dict:
        """CPU figures over the samples closest to [t0, t1]."""
        s = [x for x in self.samples if t0 - self.period <= x[0] <= t1 + self.period]
        if len(s) < 2:
            return {}
        a, b = s[0], s[-1]
        span = b[0] - a[0]
        hz = os.sysconf("SC_CLK_TCK")
        out = {"window_s": span, "cores": os.cpu_count()}
        if a[1] and b[1] and b[1][1] > a[1][1]:
            out["machine_busy_frac"] = (b[1][0] - a[1][0]) / (b[1][1] - a[1][1])
            out["steal_frac"] = (b[1][2] - a[1][2]) / (b[1][1] - a[1][1])
        for role in self.pids:
            tot = 0
            for ja, jb in zip(a[2][role], b[2][role]):
                if ja is not None and jb is not None:
                    tot += jb - ja
            out[f"{role}_cores"] = tot / hz / span if span > 0 else float("nan")
        if "machine_busy_frac" in out:  # what the rest of the machine (other jobs) used meanwhile
            ours = sum(out[f"{role}_cores"] for role in self.pids)
            out["others_cores"] = max(0.0, out["machine_busy_frac"] * (out["cores"] or 1) - ours)
        out["rss_mb_max"] = max(x[3] for x in s)
        avail = [x[4] for x in s if x[4] is not None]
        out["mem_available_mb_min"] = min(avail) if avail else None
        out["loadavg_end"] = os.getloadavg()
        return out
