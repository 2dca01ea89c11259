"""The one runner of a LaunchPlan (mrta/launch/plan.py): the router, the stages awaited by their ready lines,
the run watched until the allocator exits (or Ctrl-C, or a fault ends it), then every child stopped in order."""

from __future__ import annotations

import logging
import os
import sys
import threading
import time

from mrta.launch.plan import PROGRAM, LaunchPlan, Process, plan_from_args
from mrta.launch.supervisor import RELAY, Child, shutdown, wait_ready
from mrta.wire.process import PARENT_ENV

log = logging.getLogger("mrta.launch")


def child_env(plan: LaunchPlan, recording_id: str) -> dict:
    """Every child's environment: the launcher's, one BLAS thread, unbuffered output, the launcher's pid (the
    children stop when it dies), the recording id and the plan's own variables."""
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1", PYTHONUNBUFFERED="1", MPLBACKEND="Agg")
    env.update({PARENT_ENV: str(os.getpid()), "MRTA_RECORDING_ID": recording_id}, **plan.env)
    return env


def argv_of(p: Process) -> list[str]:
    """The planned command as started: `mrta ARGS` is `python -m mrta.cli ARGS` with this interpreter."""
    assert p.argv[0] == PROGRAM
    return [sys.executable, "-m", "mrta.cli", *p.argv[1:]]


class Runner:
    """Starts and stops the plan's children; `children` (name -> Child) is shared with the fault runner under
    `lock`. The router runs in this process (`router`, a zenoh session) unless a fault needs it as a child."""

    def __init__(
        self,
        plan: LaunchPlan,
        env: dict,
        ready_timeout: float,
        grace: float,
        stop: threading.Event,
        forced: threading.Event | None = None,
    ):
        self.plan, self.env, self.ready_timeout, self.grace, self.stop = plan, env, ready_timeout, grace, stop
        self.forced = forced if forced is not None else threading.Event()  # a second Ctrl-C: kill, do not await
        self.children: dict[str, Child] = {}
        self.lock = threading.Lock()
        self.router = None  # the in-process router's zenoh session

    def start_router_child(self) -> str | None:
        """The plan's router as a child `mrta router` (restartable on its port); why it failed, or None."""
        assert self.plan.router is not None
        self.children["router"] = Child("router", argv_of(self.plan.router), self.env, stderr=RELAY)
        why = wait_ready([self.children["router"]], self.ready_timeout, self.stop)
        if why is not None:
            shutdown(list(self.children.values()), self.grace)
        return why

    def start_stages(self) -> int:
        """Each stage started together and awaited; 0 when all are ready (or interrupted), 1 when one failed."""
        for stage in self.plan.stages:
            started = [Child(p.name, argv_of(p), self.env, stderr=RELAY) for p in stage]
            with self.lock:
                self.children.update((c.name, c) for c in started)
            why = wait_ready(started, self.ready_timeout, self.stop)
            if why == "interrupted":
                return 0
            if why is not None:
                log.error("%s: stopping", why)
                return 1
        return 0

    def allocator_ready(self) -> bool:
        c = self.children.get("allocator")
        return c is not None and c.ready.is_set()

    def supervise(self, faults, realtime: bool, settle: float, leaving=()) -> int:
        """Until the allocator exits (its status: 0 or 1), Ctrl-C, or a fault that ended the run has settled.
        `leaving`: the robots a remove_robot event takes out (their agents exit 0: docs/missions.md)."""
        reported: set = set()
        while not self.stop.is_set():
            self.stop.wait(0.1)
            with self.lock:  # a fault's kill or restart happens under this lock: this view is consistent
                if faults is not None and faults.ended_run_at is not None:
                    settled = time.monotonic() >= faults.ended_run_at + settle
                    if settled and (faults.done.is_set() or not realtime):
                        log.info("a fault ended the run: stopping")
                        return 0
                    continue
                allocator = self.children["allocator"]
                if not allocator.running:
                    if allocator.proc.returncode != 0:
                        log.error("the allocator exited with status %s", allocator.proc.returncode)
                        return 1
                    return 0
                for c in self.children.values():
                    if c is not allocator and not c.running and c.proc not in reported:
                        reported.add(c.proc)
                        if c.proc.returncode == 0 and c.name.removeprefix("agent ") in leaving:
                            log.info("%s left the team (its remove_robot event)", c.name)
                        elif faults is None or not faults.killed(c.name):
                            log.warning("%s exited with status %s", c.name, c.proc.returncode)
        return 0

    def stop_all(self, faults) -> None:
        """SIGTERM to every child, the allocator first (it writes the outputs while the rest stops), a router
        child last; a child still running after the grace is killed, and that is reported."""
        t0 = time.monotonic()
        with self.lock:
            order = sorted(self.children.values(), key=lambda c: (c.name != "allocator", c.name == "router"))
        killed = {c.name for c in order if faults is not None and faults.killed(c.name)}
        for name, why in shutdown(order, self.grace, force=self.forced):
            if name in killed:
                continue
            if why == "killed":
                forced = self.forced.is_set()
                log.warning("%s killed (%s)", name, "a second Ctrl-C" if forced else f"not stopped in {self.grace:g} s")
            else:
                log.warning("%s exited with status %s", name, why)
        if self.children:
            log.info("all %d processes stopped in %.2f s", len(self.children), time.monotonic() - t0)


def viewer_url(args) -> str | None:
    """The running viewer the launch streams to: --rerun-url, or the local one at --grpc-port (--rerun-connect)."""
    return args.rerun_url or (f"rerun+http://127.0.0.1:{args.grpc_port}/proxy" if args.rerun_connect else None)


def _start_viewer(args, log) -> tuple:
    """(viewer kind, its URL or None, every URL the processes stream to, the --record recorder or None)."""
    from mrta.wire.session import free_tcp_port

    viewer, url = args.viewer, viewer_url(args)
    if url:
        viewer = "url"  # a viewer the user runs: stream to it, start none
    if viewer == "native" and not _has_screen():
        log.warning("no screen (DISPLAY/WAYLAND_DISPLAY unset): serving the web viewer instead")
        viewer = "web"
    if viewer == "web":
        from mrta.run.viz_sinks import start_web_viewer

        url = start_web_viewer(args.grpc_port, args.web_port)
    elif viewer == "native":
        import rerun as rr

        rr.spawn(port=args.grpc_port, connect=False)
        url = f"rerun+http://127.0.0.1:{args.grpc_port}/proxy"
    recorder = None
    urls = [url] if url else []
    if args.record:  # every process streams to a recorder, which writes one merged .rrd
        from mrta.run.viz_sinks import start_recorder

        recorder, rec_url = start_recorder(args.record, free_tcp_port())
        urls = [u for u in (url, rec_url) if u]
    return viewer, url, urls, recorder


def _has_screen() -> bool:
    if sys.platform.startswith("linux"):
        return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))
    return True


def _open_router(args, listen: list):
    """The router as a zenoh session of this process (its listen endpoints, the --secure or --config file)."""
    import zenoh

    from mrta.errors import UserError
    from mrta.wire.session import ConfigError, identity_file, zenoh_config

    router_file = str(identity_file(args.secure, "router")) if args.secure else args.zenoh_config
    try:
        return zenoh.open(zenoh_config("router", (), listen, router_file, gossip=args.gossip_scouting))
    except ConfigError as exc:
        raise UserError(str(exc)) from exc
    except Exception as exc:
        raise UserError(f"cannot start the router on {listen}: {str(exc).split(' at /')[0]}") from exc


def _fault_runner(args, scenario, faults, endpoints: list, run: Runner):
    """(the launcher's own watch session, the FaultRunner) for the scripted faults, or (None, None)."""
    from mrta.errors import UserError
    from mrta.launch.faults import FaultRunner, Watch
    from mrta.wire.session import identity_file

    if not faults:
        return None, None
    viewer_id = str(identity_file(args.secure, "viewer")) if args.secure else None
    try:
        watch = Watch(endpoints, args.team, scenario.robot_ids, args.realtime, viewer_id)
    except Exception as exc:
        raise UserError(f"the launcher's fault watch cannot connect to {endpoints}: {exc}") from exc
    return watch, FaultRunner(faults, run.children, run.lock, watch, scenario.dt, run.stop)


def run_launch(args, scenario, faults, endpoints: list, listen: list, recording_id: str, log) -> int:
    """Start the plan, watch the run, stop everything; the exit status (0, or 1 when a process failed)."""
    from pathlib import Path

    from mrta.errors import UserError
    from mrta.launch.faults import SETTLE
    from mrta.wire.process import stop_event

    forced = threading.Event()  # a second Ctrl-C: the children are killed, not awaited
    stop = stop_event(on_force=lambda _sig: forced.set())
    out = Path(args.out) if args.out else Path("out") / scenario.name
    plan = plan_from_args(args, scenario, endpoints, listen, recording_id, [])
    run = Runner(plan, {}, args.ready_timeout, args.grace, stop, forced)
    if listen:  # a child `mrta router` (restartable on its port) when a fault names the router
        if any(f.process == "router" for f in faults):
            run.env = child_env(run.plan, recording_id)
            why = run.start_router_child()
            if why is not None:
                raise UserError(f"cannot start the router on {listen}: {why}")
        else:
            run.router = _open_router(args, listen)
        log.info(
            "router on %s%s%s",
            ", ".join(listen),
            " (mutual TLS, access control)" if args.secure else "",
            " (a child process: it has faults)" if "router" in run.children else "",
        )
    recorder = watch = faulter = None
    viewer = url = None
    status = 0
    try:
        viewer, url, urls, recorder = _start_viewer(args, log)
        if url:  # the designed layout before any process logs (this launch's recording id only)
            from mrta.run.viz_sinks import send_blueprint_first

            send_blueprint_first(url, scenario, recording_id)
        run.plan = plan_from_args(args, scenario, endpoints, listen, recording_id, urls)
        run.env = child_env(run.plan, recording_id)
        watch, faulter = _fault_runner(args, scenario, faults, endpoints, run)
        status = run.start_stages()
        if status == 0 and run.allocator_ready():
            log.info(
                "running%s%s: Ctrl-C to stop",
                f" (viewer: {url})" if url else "",
                f", {len(faults)} scripted faults" if faults else "",
            )
            if faulter is not None:
                faulter.start()
            progress = _watch_progress(
                run.router, args.team, f"{scenario.name} {args.mode}", args.steps or scenario.steps, args.quiet
            )
            leaving = {e.value for e in scenario.events if e.op == "remove_robot"}
            status = run.supervise(faulter, args.realtime, SETTLE, leaving)
            if progress is not None:
                progress[1].undeclare()
                progress[0].close()
    finally:
        _finish(run, faulter, watch, recorder, args, scenario, out, log)
    if viewer == "web" and url and status == 0 and not stop.is_set() and sys.stdin.isatty():
        log.info("the run is over; the web viewer keeps serving: Ctrl-C to quit")
        stop.wait()
    if viewer == "web":
        from mrta.run.viz_sinks import stop_web_viewers

        stop_web_viewers()
    if (out / "summary.json").exists():
        print(f"outputs in {out}/", flush=True)
    return status


def _finish(run: Runner, faulter, watch, recorder, args, scenario, out, log) -> None:
    """After the run (in every case): the fault runner halted, the children stopped, the recording closed, the
    fault table reported, the router closed."""
    if faulter is not None:
        faulter.halt.set()
        if faulter.is_alive():
            faulter.join(2.0)  # it continues what it stopped
    run.stop_all(faulter)
    if recorder is not None:  # after the children: their last logs are in
        from mrta.run.viz_sinks import stop_recorder

        stop_recorder(recorder)
        _note_recording(out / "summary.json", args.record)
    if watch is not None:
        if faulter is not None and any(a is not None for a in faulter.at):
            _report_faults(faulter, run.children, scenario.robot_ids, args.realtime, out, scenario, log)
        watch.close()
    if run.router is not None:
        run.router.close()


def _report_faults(runner, children, robot_ids, realtime: bool, out, scenario, log) -> None:
    """The fault table on stdout, and the figures in out/summary.json under "faults" (created if the allocator
    wrote none: it was killed)."""
    import json

    from mrta.launch.fault_report import fault_table

    stats = [c.stats for c in list(children.values()) + runner.lives if c.name.startswith("agent ")]
    rows = runner.report(robot_ids, stats, realtime)
    reported = sorted({st["robot"] for st in stats if st})
    path = out / "summary.json"
    try:
        summary = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        summary = {"scenario": scenario.name, "allocator_outputs": False}
    summary["faults"] = rows
    summary["faults_agents_reporting"] = reported
    out.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(summary, indent=2), encoding="utf-8")
    print("faults (s from the fault; recover: from its end; docs/faults.md)", flush=True)
    print(fault_table(rows), flush=True)
    bad = sum(r["stale_applied"] or 0 for r in rows)
    if bad:
        log.warning("%d stale commands applied during the faults", bad)


def _watch_progress(router, team: str, label: str, steps: int, quiet: bool = False):
    """(RunProgress, subscriber) counting the allocator's Allocation messages (one per step) on the
    launcher's own router session; None when the launcher runs no router (--connect)."""
    if router is None:
        return None
    from mrta.run.progress import RunProgress
    from mrta.wire import Keys

    progress = RunProgress(label, steps, quiet=quiet)
    count = [0]

    def on_allocation(_sample) -> None:  # not decoded: a count is all a progress bar needs
        count[0] += 1
        progress(min(count[0], steps))

    return progress, router.declare_subscriber(Keys(team).allocation, on_allocation)


def _note_recording(summary_path, record: str) -> None:
    """summary.json names the launch's merged recording (the recorder wrote it, not the allocator)."""
    import json

    try:
        summary = json.loads(summary_path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return
    summary["recording"] = str(record)
    summary_path.write_text(json.dumps(summary, indent=2), encoding="utf-8")
