"""Who used the host's cores while the viewer was watched: CPU seconds of a process and its descendants
(/proc, Linux), sampled while the team runs; the bench reports them per wall-clock second (cores)."""

from __future__ import annotations

import os

TICK = os.sysconf("SC_CLK_TCK") if hasattr(os, "sysconf") else 100


def _stats() -> dict[int, tuple[int, float]]:
    """{pid: (parent pid, CPU s of the process and its waited-for children)} of every process now."""
    out = {}
    for name in os.listdir("/proc") if os.path.isdir("/proc") else ():
        if not name.isdigit():
            continue
        try:
            with open(f"/proc/{name}/stat", "rb") as f:
                raw = f.read().decode(errors="replace")
        except OSError:
            continue
        fields = raw[raw.rfind(")") + 2 :].split()  # after the command's name, which may hold spaces
        utime, stime, cutime, cstime = (int(x) for x in fields[11:15])
        out[int(name)] = (int(fields[1]), (utime + stime + cutime + cstime) / TICK)
    return out


def tree_seconds(stats: dict, root: int) -> float:
    """CPU s of `root` and all its descendants in `stats` (of `_stats`)."""
    children: dict[int, list[int]] = {}
    for pid, (ppid, _) in stats.items():
        children.setdefault(ppid, []).append(pid)
    total, todo = 0.0, [root]
    while todo:
        pid = todo.pop()
        if pid in stats:
            total += stats[pid][1]
        todo += children.get(pid, [])
    return total


def host_busy_seconds() -> float:
    """CPU s the host's cores have been busy (not idle nor waiting) since boot, all cores summed."""
    with open("/proc/stat") as f:
        fields = [int(x) for x in f.readline().split()[1:]]
    idle = fields[3] + (fields[4] if len(fields) > 4 else 0)
    return (sum(fields[:8]) - idle) / TICK


def sample(roots: dict[str, int]) -> dict[str, float]:
    """{name: CPU s of that root's process tree} and "host": the busy CPU s of every core."""
    stats = _stats()
    out = {name: tree_seconds(stats, pid) for name, pid in roots.items()}
    out["host"] = host_busy_seconds()
    return out


def cores(samples: list[tuple[float, dict]], start: float, end: float) -> dict[str, float]:
    """Per name, the cores used between the first sample at or after `start` and the last at or before `end`
    ([(wall s, sample)]); empty when fewer than two samples fall in."""
    kept = [(w, s) for w, s in samples if start <= w <= end]
    if len(kept) < 2 or kept[-1][0] <= kept[0][0]:
        return {}
    (w0, a), (w1, b) = kept[0], kept[-1]
    return {k: (b[k] - a[k]) / (w1 - w0) for k in a if k in b}
