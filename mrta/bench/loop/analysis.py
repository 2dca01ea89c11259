"""The loop benchmark's analysis: pairing each command with the state its step used, the figures, the targets."""

from __future__ import annotations

from mrta.run.tables import render
from mrta.sim.lazy import np  # numpy at first use: the instrumented agent nodes import this package

TARGET_HZ = 30.0
TARGET_P99_MS = 5.0
TARGET_ROBOTS = 16
TARGET_AGENT_MB = 30.0  # resident memory of one agent process
TARGET_COMPUTE_MS = 3.0  # step compute p99 at TARGET_ROBOTS
TARGET_BIG_TEAM = 64  # robots: 30 Hz held, no command lost


def _pct(a, q) -> float:
    a = np.asarray(a, dtype=float)
    return float(np.percentile(a, q)) if a.size else float("nan")


def analyse(hook: dict, agents: dict, warmup: float) -> dict:
    """The figures of one run from the allocator's step records and each agent's publish/arrival records.

    agents: {robot: {"pub": [(state seq, publish time)], "rx": [(command seq, arrival time)]}}.
    """
    dt = float(hook["dt"])
    t0 = float(hook["t0"])
    pub = {(rid, int(k)): float(t) for rid, rec in agents.items() for k, t in rec.get("pub", ())}
    arrival = {}  # seq -> (robot, arrival time); the first arrival counts
    for rid, rec in agents.items():
        for seq, t in rec.get("rx", ()):
            arrival.setdefault(int(seq), (rid, float(t)))

    steps = [s for s in hook["steps"] if s["t"] >= warmup]
    if len(steps) < 2:
        raise RuntimeError(f"only {len(steps)} allocator steps in the measured window")
    span = steps[-1]["t"] - steps[0]["t"] + dt  # each step covers one period
    v, per_robot, unmatched, lost, late = _pair(steps, agents, pub, arrival, t0)
    latency, age, reaction, compute, oneway = v["latency"], v["age"], v["reaction"], v["compute"], v["oneway"]
    miqp, solve, send, behind = v["miqp"], v["solve"], v["send"], v["behind"]
    if not per_robot:
        raise RuntimeError("no records from any agent: nothing to pair")
    period = np.diff(np.array([s["t"] for s in steps]))
    rates = np.array([per_robot[r] / span for r in per_robot])
    ms = 1e3
    return {
        "robots": len(per_robot),
        "robots_measured": len(per_robot),
        "dt": dt,
        "window_s": span,
        "steps": len(steps),
        "allocator_rate_hz": len(steps) / span,
        "rate_hz_per_robot_mean": float(rates.mean()),
        "rate_hz_per_robot_min": float(rates.min()),
        "rate_hz_by_robot": {r: per_robot[r] / span for r in per_robot},
        "period_ms_p50": _pct(period, 50) * ms,
        "period_ms_p99": _pct(period, 99) * ms,
        "period_ms_max": float(period.max()) * ms,
        "latency_ms_p50": _pct(latency, 50) * ms,
        "latency_ms_p99": _pct(latency, 99) * ms,
        "latency_ms_max": float(np.max(latency)) * ms if latency else float("nan"),
        "age_ms_p50": _pct(age, 50) * ms,
        "age_ms_p99": _pct(age, 99) * ms,
        "reaction_ms_p50": _pct(reaction, 50) * ms,
        "reaction_ms_p99": _pct(reaction, 99) * ms,
        "step_compute_ms_p50": _pct(compute, 50) * ms,
        "step_compute_ms_p99": _pct(compute, 99) * ms,
        "state_to_allocator_ms_p50": _pct(oneway, 50) * ms,
        "state_to_allocator_ms_p99": _pct(oneway, 99) * ms,
        "solve_ms_p50": _pct(solve, 50) * ms,
        "solve_ms_p99": _pct(solve, 99) * ms,
        "send_ms_p50": _pct(send, 50) * ms,
        "send_ms_p99": _pct(send, 99) * ms,
        "start_after_grid_ms_p50": _pct(behind, 50) * ms,
        "start_after_grid_ms_p99": _pct(behind, 99) * ms,
        **{f"{name}_ms_p50": _pct(v[name], 50) * ms for name in PARTS},
        "miqp_ms_median": float(np.nanmedian(miqp)) * ms,
        "miqp_ms_p99": _pct(miqp, 99) * ms,
        "commands": int(sum(per_robot.values())),
        "commands_lost": lost,
        "commands_unmatched": unmatched,
        "late_frac": late / max(1, sum(len(s["ids"]) for s in steps)),
        "pairs": len(latency),
        "allocator_events": hook.get("events", {}),
        "dropped": hook.get("dropped", {}),
    }


# where a command's latency goes, in order: the allocator's wait for the team's last state (from the used state's
# receipt to the step start), the step's start to its solve (taking the states in, judging), rows and MIQP, the
# team filter, then from the last command put to each arrival (transit, and the commands put before it)
PARTS = ("wait", "prepare", "rows_miqp", "filter", "down")


def _pair(steps: list, agents: dict, pub: dict, arrival: dict, t0: float) -> tuple:
    """Each step's commands paired with their arrival and the publication of the state used:
    ({series name: values}, {robot: commands arrived}, unmatched, lost, late)."""
    names = ("latency", "age", "reaction", "compute", "oneway", "miqp", "solve", "send", "behind")
    v: dict = {k: [] for k in names + PARTS}
    latency, age, reaction, compute, oneway = v["latency"], v["age"], v["reaction"], v["compute"], v["oneway"]
    miqp, solve, send, behind = v["miqp"], v["solve"], v["send"], v["behind"]
    unmatched = lost = late = 0
    per_robot: dict = {}
    prev_used: dict = {}  # robot -> seq of the state the previous step used
    for s in steps:
        for rid, used in zip(s["ids"], s["used"]):
            late += used is not None and prev_used.get(rid) == used[0]  # stepped again from the same state
        prev_used = {rid: used[0] for rid, used in zip(s["ids"], s["used"]) if used is not None}
        start = t0 + s["t"]
        compute.append(s["t_out"] - start)
        solve.append(s.get("t_solved", float("nan")) - start)
        behind.append(start - s.get("grid", float("nan")))
        send.append(s.get("t_sent", float("nan")) - s.get("t_solved", float("nan")))
        miqp.append(s["miqp"])
        timing = s.get("timing", {})
        v["prepare"].append(s.get("t_in", float("nan")) - start)
        v["rows_miqp"].append(timing.get("miqp", float("nan")) + timing.get("rows_and_update", float("nan")))
        v["filter"].append(timing.get("safety_filter", float("nan")))
        if s["seq1"] - s["seq0"] != len(s["ids"]):
            raise RuntimeError(f"step {s['k']}: {s['seq1'] - s['seq0']} commands for {len(s['ids'])} robots")
        for i, (rid, used) in enumerate(zip(s["ids"], s["used"])):
            if rid not in agents:  # no records from this agent (killed before it wrote them): not counted
                unmatched += 1
                continue
            per_robot.setdefault(rid, 0)
            cmd = arrival.get(s["seq0"] + i)
            if cmd is None:
                lost += 1
                continue
            if cmd[0] != rid:
                raise RuntimeError(f"command seq {s['seq0'] + i} was for {rid}, arrived at {cmd[0]}")
            per_robot[rid] += 1
            reaction.append(cmd[1] - start)
            v["down"].append(cmd[1] - s.get("t_sent", float("nan")))
            t_pub = pub.get((rid, used[0])) if used is not None else None
            if t_pub is None:
                unmatched += 1
                continue
            latency.append(cmd[1] - t_pub)
            age.append(start - t_pub)
            oneway.append(used[2] - t_pub)
            v["wait"].append(start - used[2])
    return v, per_robot, unmatched, lost, late


def _cpu_text(f: dict) -> str:
    c = f.get("cpu", {})
    busy = c.get("machine_busy_frac")
    if busy is None:
        return "n/a"
    return (
        f"{100 * busy:.0f}% of {c.get('cores')} cores (alloc {c.get('allocator_cores', float('nan')):.2f}, "
        f"other jobs {c.get('others_cores', float('nan')):.2f})"
    )


def format_table(results: list) -> str:
    head = (
        "robots",
        "schedule",
        "rate Hz (target 30)",
        "period p99 ms",
        "latency p50 ms",
        "latency p99 ms",
        "MIQP median ms",
        "CPU load",
    )
    rows = []
    for f in results:
        rows.append(
            (
                str(f["robots"]),
                f.get("schedule", "?"),
                f"{f['rate_hz_per_robot_mean']:.1f}",
                f"{f['period_ms_p99']:.1f}",
                f"{f['latency_ms_p50']:.1f}",
                f"{f['latency_ms_p99']:.1f}",
                f"{f['miqp_ms_median']:.2f}",
                _cpu_text(f),
            )
        )
    return render(head, rows)


def format_detail(results: list) -> str:
    head = (
        "robots",
        "schedule",
        "age p50/p99 ms",
        "to allocator p50/p99 ms",
        "after grid p50/p99 ms",
        "reaction p50/p99 ms",
        "step compute p50/p99 ms",
        "solve / send p50 ms",
        "period p50 ms",
        "late %",
        "agents/router/bench cores",
        "steal %",
        "lost cmds",
        "overruns",
        "RSS MB",
        "mem avail MB",
    )
    rows = []
    for f in results:
        c = f.get("cpu", {})
        rows.append(
            (
                str(f["robots"]),
                f.get("schedule", "?"),
                f"{f['age_ms_p50']:.1f} / {f['age_ms_p99']:.1f}",
                f"{f['state_to_allocator_ms_p50']:.1f} / {f['state_to_allocator_ms_p99']:.1f}",
                f"{f.get('start_after_grid_ms_p50', float('nan')):.1f} / "
                f"{f.get('start_after_grid_ms_p99', float('nan')):.1f}",
                f"{f['reaction_ms_p50']:.1f} / {f['reaction_ms_p99']:.1f}",
                f"{f['step_compute_ms_p50']:.1f} / {f['step_compute_ms_p99']:.1f}",
                f"{f.get('solve_ms_p50', float('nan')):.1f} / {f.get('send_ms_p50', float('nan')):.2f}",
                f"{f['period_ms_p50']:.1f}",
                f"{100 * f.get('late_frac', float('nan')):.1f}",
                f"{c.get('agents_cores', float('nan')):.2f} / {c.get('router_cores', float('nan')):.2f} / "
                f"{c.get('bench_cores', float('nan')):.2f}",
                f"{100 * c.get('steal_frac', float('nan')):.1f}",
                f"{f['commands_lost']}/{f['commands'] + f['commands_lost']}",
                str(f["allocator_events"].get("overruns", "?")),
                f"{c.get('rss_mb_max', 0):.0f}",
                f"{c.get('mem_available_mb_min') or 0:.0f}",
            )
        )
    return render(head, rows)


def format_parts(results: list, floors: dict) -> str:
    """Where the latency goes (p50s, ms), each team's event run next to its floor's echo: the team's age is
    transit up + wait, its reaction prepare + rows/MIQP + filter + send + down; the floor's reaction is the echo's
    puts and the transit back."""
    head = ("robots", "", "latency", "transit up", "wait for team", "prepare", "rows+MIQP", "filter", "send", "down")
    rows = []
    nan = float("nan")
    for f in results:
        parts = ("wait", "prepare", "rows_miqp", "filter", "send", "down")
        rows.append(
            (str(f["robots"]), "team", f"{f['latency_ms_p50']:.1f}", f"{f['state_to_allocator_ms_p50']:.1f}")
            + tuple(f"{f.get(p + '_ms_p50', nan):.2f}" for p in parts)
        )
        fl = floors.get(f["scenario"], {})
        if "age_ms_p50" in fl:
            lat, age, echo, react = (
                fl.get(k, nan) for k in ("latency_ms_p50", "age_ms_p50", "echo_ms_p50", "reaction_ms_p50")
            )
            rows.append(
                (
                    str(f["robots"]),
                    "floor",
                    f"{lat:.1f}",
                    f"{age:.1f} (with its wait)",
                    "-",
                    "-",
                    "-",
                    "-",
                    f"{echo:.2f}",
                    f"{react - echo:.2f}",
                )
            )
    return render(head, rows)


def held(f: dict) -> bool:
    """30 Hz held: every robot commanded at >= 98 % of 1/dt and the step period's p99 within 1.5 dt."""
    return f["rate_hz_per_robot_min"] >= 0.98 / f["dt"] and f["period_ms_p99"] <= 1.5e3 * f["dt"]


def targets(results: list) -> list:
    """The target lines (PASS/MISS), for the team of TARGET_ROBOTS robots if it was measured."""
    f = next((r for r in results if r["robots"] == TARGET_ROBOTS), None)
    if f is None:
        return [
            f"target: 30 Hz held with p99 latency <= {TARGET_P99_MS:g} ms at {TARGET_ROBOTS} robots: "
            f"not measured (no {TARGET_ROBOTS}-robot team in this run)"
        ]
    ok = held(f)
    rate = f"rate {f['rate_hz_per_robot_min']:.1f} Hz min / period p99 {f['period_ms_p99']:.1f} ms"
    out = []
    for name, key in (("latency", "latency_ms_p99"), ("reaction latency (no sampling wait)", "reaction_ms_p99")):
        verdict = "PASS" if ok and f[key] <= TARGET_P99_MS else "MISS"
        out.append(
            f"target: 30 Hz held with p99 {name} <= {TARGET_P99_MS:g} ms at {TARGET_ROBOTS} robots: "
            f"{rate} ({'held' if ok else 'not held'}), p99 {f[key]:.1f} ms -> {verdict}"
        )
    return out


SECURE_RATE_RATIO = 0.98  # target: the secured team holds the plain team's command rate...
SECURE_P99_RATIO = 1.25  # ...with a p99 latency at most this many times the plain one


def format_secure(pairs: list) -> str:
    """Plain against secured (mutual TLS + ACL), the same team in the same run: figures and ratios."""
    head = (
        "robots",
        "rate Hz plain / TLS",
        "ratio",
        "latency p50 ms plain / TLS",
        "ratio",
        "latency p99 ms plain / TLS",
        "ratio",
        "router cores plain / TLS",
    )
    rows = []
    for plain, tls in pairs:
        rows.append(
            (
                str(plain["robots"]),
                f"{plain['rate_hz_per_robot_mean']:.1f} / {tls['rate_hz_per_robot_mean']:.1f}",
                f"{tls['rate_hz_per_robot_mean'] / plain['rate_hz_per_robot_mean']:.3f}",
                f"{plain['latency_ms_p50']:.2f} / {tls['latency_ms_p50']:.2f}",
                f"{tls['latency_ms_p50'] / plain['latency_ms_p50']:.2f}",
                f"{plain['latency_ms_p99']:.2f} / {tls['latency_ms_p99']:.2f}",
                f"{tls['latency_ms_p99'] / plain['latency_ms_p99']:.2f}",
                f"{plain.get('cpu', {}).get('router_cores', float('nan')):.2f} / "
                f"{tls.get('cpu', {}).get('router_cores', float('nan')):.2f}",
            )
        )
    return render(head, rows)


def secure_targets(pairs: list) -> list:
    """PASS/MISS per team: the secured run holds the plain rate with a bounded p99 latency ratio."""
    out = []
    for plain, tls in pairs:
        rate = tls["rate_hz_per_robot_mean"] / plain["rate_hz_per_robot_mean"]
        p99 = tls["latency_ms_p99"] / plain["latency_ms_p99"]
        ok = rate >= SECURE_RATE_RATIO and p99 <= SECURE_P99_RATIO
        out.append(
            f"target: secured {plain['robots']} robots hold >= {SECURE_RATE_RATIO:g}x the plain rate with "
            f"p99 latency <= {SECURE_P99_RATIO:g}x plain: rate {rate:.3f}x, p99 {p99:.2f}x -> "
            f"{'PASS' if ok else 'MISS'}"
        )
    return out


def scale_targets(results: list) -> list:
    """Issue 12's other targets (PASS/MISS): step compute p99 at 16 robots, 64 robots held with no lost
    command, agent resident memory; each 'not measured' without its team."""
    by_n = {r["robots"]: r for r in results}
    out = []
    f = by_n.get(TARGET_ROBOTS)
    if f is None:
        out.append(f"target: step compute p99 <= {TARGET_COMPUTE_MS:g} ms at {TARGET_ROBOTS} robots: not measured")
    else:
        v = "PASS" if f["step_compute_ms_p99"] <= TARGET_COMPUTE_MS else "MISS"
        out.append(
            f"target: step compute p99 <= {TARGET_COMPUTE_MS:g} ms at {TARGET_ROBOTS} robots: "
            f"p99 {f['step_compute_ms_p99']:.1f} ms (p50 {f['step_compute_ms_p50']:.1f}) -> {v}"
        )
    f = by_n.get(TARGET_BIG_TEAM)
    if f is None:
        out.append(
            f"target: 30 Hz held with 0 lost commands at {TARGET_BIG_TEAM} robots: not measured "
            f"(mrta bench loop --scenario team64)"
        )
    else:
        v = "PASS" if held(f) and f["commands_lost"] == 0 else "MISS"
        out.append(
            f"target: 30 Hz held with 0 lost commands at {TARGET_BIG_TEAM} robots: rate "
            f"{f['rate_hz_per_robot_min']:.1f} Hz min / period p99 {f['period_ms_p99']:.1f} ms "
            f"({'held' if held(f) else 'not held'}), lost {f['commands_lost']} -> {v}"
        )
    f = max(results, key=lambda r: r["robots"])
    rss, hwm = f.get("agent_rss_mb_median", float("nan")), f.get("agent_hwm_mb_median", float("nan"))
    v = "PASS" if max(rss, hwm) <= TARGET_AGENT_MB else "MISS"
    shared = (
        (
            f" (PSS {f['agent_pss_mb_median']:.1f} MB, private {f['agent_private_mb_median']:.1f} MB: VmRSS also "
            "counts the shared libraries' pages, the same in every process)"
        )
        if "agent_pss_mb_median" in f
        else ""
    )
    out.append(
        f"target: agent resident memory <= {TARGET_AGENT_MB:g} MB: median agent of {f['robots']}: VmRSS "
        f"{rss:.1f} MB, peak VmHWM {hwm:.1f} MB{shared} -> {v}"
    )
    return out
