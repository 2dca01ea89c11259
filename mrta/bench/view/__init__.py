"""`mrta bench view`: what a real-time team logs, how soon the live web viewer shows it, in a real browser.

    mrta bench view [--scenario team16] [--steps N] [--out DIR] [--json FILE]

It serves a web viewer on loopback, opens it in headless Chromium at 1280x720 with software GL (browser.py:
the DevTools protocol on a pipe) and waits until its page has started, then launches the team in real time
streaming to it with a recording (`mrta launch SCENARIO --realtime --mode baseline --rerun-url URL --record
...`), and collects the viewer's own time updates stamped with the
browser's clock while the team runs. The team's live view stamps the wall-clock time of a step once a second
(viz.CLOCK, in the recording); latency.py pairs each stamp with the first moment the viewer showed that run
time. Stamps from the first SETTLE s after the viewer first showed the run are left out.
Screenshots when the view reaches 20 s and 60 s of the run (or when the run ends). It prints the latency
figures, the viewer's frame rate and the host's load, and PASS/MISS against the 1 s target (never a failure).
What a viewer costs: docs/performance.md sec. 14.
"""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path
from urllib.parse import quote

from mrta.bench.view.latency import TARGET_S, figures, shown_times, stamps_from_recording

STOP = threading.Event()  # set by SIGTERM or Ctrl-C: the team is stopped, the figures so far reported
SETTLE = 5.0  # s after the viewer's first update before stamps count
SHOTS = (20.0, 60.0)  # run times (s) of the screenshots

POLL = 0.5  # s between reads of the page's events
POLL_WAIT = 5.0  # s a read may wait for the page while the team runs (a busy page answers later)
FINAL_WAIT = 120.0  # s the last read and a screenshot may wait
READY_TIMEOUT = 600.0  # s the launch's processes may take to be ready on a loaded host
LOAD_TIMEOUT = 600.0  # s the viewer's page may take to load (its wasm compiles in software, slowly when loaded)


def _launch(args, out: Path, url: str) -> subprocess.Popen:
    """The team in real time streaming to the viewer at `url`, or (--replay) a recording streamed at its pace."""
    cmd = [sys.executable, "-m", "mrta.cli", "launch", args.scenario, "--realtime", "--mode", "baseline"]
    cmd += ["--rerun-url", url, "--record", str(out / "view.rrd"), "--out", str(out / "run")]
    cmd += ["--steps", str(args.steps), "--seed", str(args.seed), "--ready-timeout", str(READY_TIMEOUT)]
    cmd += ["--agent-view"] if getattr(args, "agent_view", False) else []
    if getattr(args, "replay", None):
        seconds = str(args.steps / 30.0)
        cmd = [sys.executable, "-m", "mrta.bench.view.replay", args.replay, url, str(out / "view.rrd"), args.scenario]
        cmd += [seconds, "0.2"]  # a lock-step recording regrouped as a real-time run sends it (replay.rebatch)
    log = open(out / "launch.log", "w")
    return subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=log, stderr=subprocess.STDOUT)


def _wait_started(browser, timeout: float) -> float:
    """Wait until the viewer's page has loaded and started (its wasm compiled); the browser's clock then, s."""
    from mrta.bench.view.browser import Busy

    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline and not STOP.is_set():
        try:
            data = browser.drain(timeout=POLL_WAIT)
        except Busy:
            continue
        for ms, event in data["events"]:
            if event == "started":
                return ms / 1000.0
        time.sleep(POLL)
    raise RuntimeError(f"the viewer's page did not start within {timeout:g} s")


def _watch(browser, team: subprocess.Popen, out: Path, roots: dict) -> dict:
    """Read the page's events until the team ends, then what is left (the events wait in the page while its
    thread is busy: their stamps are the browser's); the screenshots on the way; the CPU of the processes in
    `roots` ({name: pid}) and the page's main-thread time while the team runs. Returns what was seen."""
    from mrta.bench.view import cpu
    from mrta.bench.view.browser import Busy

    seen: dict = {"events": [], "frames": [], "shots": {}, "busy": 0, "cpu": [], "tasks": []}
    shown_max, ended = 0.0, None
    while True:
        if STOP.is_set() and team.poll() is None and not seen.get("stopped"):
            team.send_signal(signal.SIGINT)  # the launch stops its team and writes its outputs, as on Ctrl-C
            seen["stopped"] = True
        if ended is None and team.poll() is not None:
            ended = time.time()
        try:
            data = browser.drain(timeout=FINAL_WAIT if ended else POLL_WAIT)
        except Busy:
            seen["busy"] += 1
            continue
        seen["events"] += data["events"]
        seen["frames"].append((data["now"] / 1000.0, data["frames"]))
        if not ended:
            seen["cpu"].append((time.time(), cpu.sample(roots)))
            try:
                seen["tasks"].append((data["now"] / 1000.0, browser.task_seconds(timeout=POLL_WAIT), data["frames"]))
            except Busy:
                seen["busy"] += 1
        shown_max = max([shown_max] + [s for _, s in shown_times(data["events"])])
        for at in SHOTS:
            if at not in seen["shots"] and (shown_max >= at or ended):
                try:
                    path = browser.screenshot(out / f"view_{at:.0f}s.png", timeout=FINAL_WAIT)
                    seen["shots"][at] = (str(path), shown_max, time.time())
                except Busy:
                    seen["busy"] += 1
        if ended:
            seen["ended"] = ended
            return seen
        time.sleep(POLL)


def _frame_rate(frames: list, start: float) -> float:
    kept = [(b, n) for b, n in frames if b >= start]
    if len(kept) < 2 or kept[-1][0] <= kept[0][0]:
        return math.nan
    return (kept[-1][1] - kept[0][1]) / (kept[-1][0] - kept[0][0])


def _roots(browser, team: subprocess.Popen) -> dict:
    """The processes whose CPU is reported: the browser, the team (the launch and its children), the viewer server."""
    from mrta.run.viz_sinks import _SERVERS

    roots = {"browser": browser.proc.pid, "team": team.pid}
    if _SERVERS:
        roots["viewer server"] = _SERVERS[-1].pid
    return roots


def _frame_cost(tasks: list, start: float) -> float:
    """The page's main-thread seconds per frame drawn (ingestion included) from [(browser s, task s, frames)]."""
    kept = [(t, n) for b, t, n in tasks if b >= start]
    if len(kept) < 2 or kept[-1][1] <= kept[0][1]:
        return math.nan
    return (kept[-1][0] - kept[0][0]) / (kept[-1][1] - kept[0][1])


def _open_viewer(exe: str) -> tuple:
    """A web viewer of this process's and the browser showing it, started: (browser, gRPC URL, s it took)."""
    from mrta.bench.view.browser import Browser
    from mrta.run.viz_sinks import start_web_viewer
    from mrta.wire.session import free_tcp_port

    web, grpc = free_tcp_port(), free_tcp_port()
    url = start_web_viewer(grpc, web)
    t0 = time.time()
    browser = Browser(exe)
    try:
        browser.open(f"http://127.0.0.1:{web}/?url={quote(url, safe='')}")
        return browser, url, _wait_started(browser, LOAD_TIMEOUT) - t0
    except BaseException:
        browser.close()
        raise


def run(args) -> dict:
    """Open the viewer (loaded before the team starts: its latency is the team's, not its loading), launch the
    team streaming to it, watch, and judge the stamps against what the viewer showed."""
    from mrta.bench.view import cpu
    from mrta.bench.view.browser import chromium
    from mrta.errors import UserError
    from mrta.run.viz import CLOCK
    from mrta.run.viz_sinks import stop_web_viewers

    exe = chromium()
    if exe is None:
        raise UserError("mrta bench view needs Chromium: apt-get install chromium (or put chrome on PATH)")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    from mrta.run import kernels

    kernels.compile_in_child()  # else an allocator compiling them under its agents' load is not ready in time
    load_before = os.getloadavg()[0]
    browser = team = None
    try:
        browser, url, load_s = _open_viewer(exe)
        t0 = time.time()
        team = _launch(args, out, url)
        seen = _watch(browser, team, out, _roots(browser, team))
    except RuntimeError as exc:  # the browser or the launch failed: one line, not a traceback
        raise UserError(f"bench view: {exc}") from exc
    finally:
        if browser is not None:
            browser.close()
        if team is not None and team.poll() is None:
            team.terminate()
            team.wait(30)
        stop_web_viewers()
    shown = shown_times(seen["events"])
    opened = shown[0][0] if shown else math.inf
    stamps = _stamps(out / "view.rrd", CLOCK)
    sent = _stamps(out / "view.rrd", None)
    fig = figures(stamps, shown, opened + SETTLE, seen["ended"] - TARGET_S)
    fig.update(
        scenario=args.scenario,
        load_s=load_s,
        viewer_up_s=opened - t0,
        frames_per_s=_frame_rate(seen["frames"], opened + SETTLE),
        frame_cost_s=_frame_cost(seen["tasks"], opened + SETTLE),
        cores=cpu.cores(seen["cpu"], opened + SETTLE, seen["ended"]),
        load=(load_before, os.getloadavg()[0]),
        shots={f"{at:.0f}": path for at, (path, _, _) in seen["shots"].items()},
        shots_show_s={f"{at:.0f}": s for at, (_, s, _) in seen["shots"].items()},
        shots_taken_s={f"{at:.0f}": w - t0 for at, (_, _, w) in seen["shots"].items()},
        page_busy=seen["busy"],
        launch_status=team.returncode,
        sent=sent,
    )
    return fig


def _stamps(path: Path, entity: str | None):
    """The stamps of `entity` in the recording, or (None) what it holds per second (latency.volume_from_recording)."""
    import warnings

    from mrta.bench.view.latency import volume_from_recording

    with warnings.catch_warnings():  # the recorder's .rrd has no footer: rerun says so, and reads it whole
        warnings.simplefilter("ignore")
        return stamps_from_recording(path, entity) if entity else volume_from_recording(path)


def report(fig: dict) -> None:
    print(
        f"mrta bench view: {fig['scenario']} in real time, the web viewer in headless Chromium 1280x720 (software GL)"
    )
    print(
        f"  the viewer's page loaded in {fig['load_s']:.1f} s (before the team started); it showed the run "
        f"{fig['viewer_up_s']:.1f} s after the launch; {fig['stamps']} stamps measured (one a second)"
    )
    print(
        f"  latency  p50 {fig['p50_s']:.2f} s   p95 {fig['p95_s']:.2f} s   max {fig['max_s']:.2f} s   "
        f"never shown {fig['unseen']}   viewer {fig['frames_per_s']:.1f} frames/s   "
        f"load {fig['load'][0]:.1f} -> {fig['load'][1]:.1f}"
    )
    used = "   ".join(f"{name} {c:.2f}" for name, c in fig["cores"].items())
    print(
        f"  a frame cost the page {fig['frame_cost_s'] * 1e3:.0f} ms of its main thread (ingestion included); "
        f"cores used while watched: {used}"
    )
    v = fig["sent"]
    print(
        f"  the viewer was sent {v['messages_per_s']:.1f} messages/s ({v['rows_per_s']:.0f} rows/s, "
        f"{v['kb_per_s']:.1f} kB/s of data) on {v['entities']} entities, over {v['run_s']:.1f} s of run time"
    )
    for at, path in fig["shots"].items():
        show, taken = fig["shots_show_s"][at], fig["shots_taken_s"][at]
        print(f"  screenshot for {at} s: {path} (taken {taken:.0f} s after the launch; the view showed {show:.1f} s)")
    if fig["ahead"]:
        print(
            f"  not a viewer figure: {fig['ahead']} stamps were shown over {TARGET_S:g} s before they were logged (the "
            "processes' run times disagree: the allocator fell behind real time)"
        )
    if fig["page_busy"]:
        print(f"  the viewer's page was too busy to answer {fig['page_busy']} times ({POLL_WAIT:g} s each)")
    verdict = "PASS" if fig["pass"] else "MISS"
    print(f"  target: every stamp shown within {TARGET_S:g} s: {verdict}")


def main(args) -> int:
    # a stop (SIGTERM, Ctrl-C) ends the team early: what was measured until then is reported
    for sig in (signal.SIGTERM, signal.SIGINT):
        signal.signal(sig, lambda *_: STOP.set())
    fig = run(args)
    report(fig)
    if getattr(args, "json", None):
        Path(args.json).write_text(json.dumps(fig, indent=1))
    return 0
