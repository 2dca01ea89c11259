"""`mrta router` and `mrta launch`: the distributed system from one file (the nodes' own commands: agents/arguments.py,
allocator/node/arguments.py, learner/node/arguments.py).

    mrta router   [--secure DIR | --config FILE] [--listen tls/0.0.0.0:7447] [--connect tls/OTHER:7447]
    mrta launch   exp1 [--mode robust|baseline] [--realtime [--schedule event|free]] [--online] [--viewer web|native|none]
                  [--record FILE] [--out DIR] [--steps N] [--skip-agent ID ...] [--listen EP] [--secure DIR] [--insecure]
                  [--faults FILE]

`launch` is the process graph in one place: a router (in the launcher, on a free loopback port, plus any
--listen endpoint), then the learner (robust mode) and one agent per robot, then the allocator, each
`python -m mrta.cli <command> --connect tcp/127.0.0.1:PORT` awaited by its "ready" line; secured, the
router listens on TLS only and each child runs with its own identity (docs/deploy.md). The allocator
streams into one live Rerun recording and writes the run's outputs into --out. When it exits, or on
Ctrl-C, every child gets SIGTERM, then SIGKILL after --grace seconds or at a second Ctrl-C (reported);
children run in their own process groups and stop by themselves if the launcher dies
(mrta/launch/supervisor.py, mrta/wire/process.py). Scripted faults: mrta/launch/faults.py, docs/faults.md.
Imports stay inside the command functions so `mrta --help` stays fast.
"""

from __future__ import annotations

import json
import sys

from mrta.allocator.node.defaults import SCHEDULE, SCHEDULES
from mrta.flags import PORT, SEED, STEPS, seconds
from mrta.launch.supervisor import GRACE

FAULTS_HELP = """\
scripted faults ([[faults]] in the scenario, or --faults FILE; docs/faults.md):
  [[faults]]
  t = 4.0                # s of run time from the allocator's first step (lock-step: step round(t/dt))
  process = "allocator"  # a robot id, "allocator", "learner" or "router"
  action = "stop"        # kill (kill -9) | stop (SIGSTOP, SIGCONT after duration) | restart (kill, start again)
  duration = 2.0         # s, stop only
The launcher performs them and measures them from outside: its own zenoh session
(states, allocations, psi, stamped at receipt) and the agents' exit stats (the
times each robot went to zero velocity, was commanded again, applied a command
older than its watchdog). It prints the fault table and writes it into
OUT/summary.json under "faults": per fault stop, drop, re-assign, recover (from
the fault's end), stale commands applied, stall (longest gap between
allocations). A fault naming the router runs the router as a child process
(`mrta router`) so it can be stopped and restarted on its port. A kill of the
allocator or the router ends the run 3 s later (unless a restart follows).
"""

READY_TIMEOUT = 180.0  # s for a child's "ready" line (a learner may train its a-priori GPs first)
# s, lock-step online: the allocator waits this long for a Psi, which may wait for a scheduled refit (an
# optimising fit takes ~0.05-0.4 s, seconds on a loaded machine); a learner that is gone is still noticed
# by its liveliness token.
ONLINE_PSI_TIMEOUT = 30.0


# --- router -------------------------------------------------------------------------------


def _cmd_router(args) -> int:
    import zenoh

    from mrta.errors import UserError
    from mrta.wire.process import DEFAULT_ROUTER, apply_rt_priority, say_ready, setup_logging, stop_event
    from mrta.wire.session import config_from_args, listen_endpoints

    try:  # the file's endpoints are kept; with neither --listen nor a file's: DEFAULT_ROUTER (loopback)
        conf = config_from_args(args, default_listen=[DEFAULT_ROUTER])
    except ValueError as exc:
        raise UserError(str(exc)) from exc
    mode = json.loads(conf.get_json("mode"))
    if mode != "router":
        raise UserError(
            f"mrta router: the session mode is {mode!r}; it must be router (use --connect to link to other routers)"
        )
    listen = listen_endpoints(conf)
    apply_rt_priority(args.rt_priority, setup_logging("router"))  # first: every thread after it inherits it
    stop = stop_event()
    try:
        with zenoh.open(conf):
            say_ready(f"router ready on {', '.join(listen)}")
            stop.wait()
    except zenoh.ZError as exc:
        raise UserError(f"zenoh: {str(exc).split(' at /')[0]}") from exc
    return 0


# --- launch ---------------------------------------------------------------------------------


def _has_screen() -> bool:
    import os

    if sys.platform.startswith("linux"):
        return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))
    return True


def _fault_plan(args, scenario, log) -> tuple:
    """The faults to perform: --faults FILE (instead of the scenario's own [[faults]]), checked against this launch."""
    from mrta.config import ScenarioError, load_faults
    from mrta.errors import UserError

    run_time = (args.steps if args.steps is not None else scenario.steps) * scenario.dt
    faults = scenario.faults
    if args.faults:
        try:
            faults = load_faults(args.faults, scenario.robot_ids, run_time)
        except ScenarioError as exc:
            raise UserError(str(exc)) from exc
        if scenario.faults:
            log.info("--faults %s replaces the scenario's %d [[faults]]", args.faults, len(scenario.faults))
    where = args.faults or scenario.source
    for k, f in enumerate(faults):
        at = f"{where}: faults[{k}]."
        if f.t >= run_time:
            raise UserError(f"{at}t: {f.t:g} s is not inside this run ({run_time:g} s)")
        if f.process == "router" and args.connect:
            raise UserError(f"{at}process: no router is started here (--connect): it cannot be faulted")
        if f.process == "learner" and args.mode != "robust":
            raise UserError(f"{at}process: no learner runs in {args.mode} mode")
        if f.process in args.skip_agent:
            raise UserError(f"{at}process: robot {f.process} runs elsewhere (--skip-agent)")
    return faults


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


def _cmd_launch(args) -> int:
    import os
    import threading
    import time
    import uuid
    from pathlib import Path

    from mrta.config import load_scenario, resolve_path
    from mrta.errors import UserError
    from mrta.launch.faults import SETTLE, FaultRunner, Watch
    from mrta.launch.supervisor import Child, shutdown, wait_ready
    from mrta.run.outputs import output_dir
    from mrta.wire.process import PARENT_ENV, setup_logging, stop_event
    from mrta.wire.session import ConfigError, check_exposure, free_tcp_port, identity_file, zenoh_config

    log = setup_logging("launch", args.verbose)
    scenario = load_scenario(args.scenario)  # a ScenarioError is a UserError: one line, status 2
    scenario_file = str(resolve_path(args.scenario).resolve())
    if args.steps is not None and args.steps <= 0:
        raise UserError("--steps must be > 0")
    unknown = [r for r in args.skip_agent if r not in scenario.robot_ids]
    if unknown:
        raise UserError(f"--skip-agent {unknown[0]}: not a robot of {scenario.name}")
    faults = _fault_plan(args, scenario, log)
    out = Path(args.out) if args.out else Path("out") / scenario.name
    forced = threading.Event()  # a second Ctrl-C: the children are killed, not awaited
    stop = stop_event(on_force=lambda _sig: forced.set())
    env = dict(
        os.environ, OPENBLAS_NUM_THREADS="1", PYTHONUNBUFFERED="1", MPLBACKEND="Agg", **{PARENT_ENV: str(os.getpid())}
    )
    base = [sys.executable, "-m", "mrta.cli"]

    # the router: a session of this process; a child `mrta router` (restartable on its port) when faulted
    router, children, lock = None, {}, threading.Lock()
    try:
        if args.secure and args.zenoh_config:
            raise ConfigError("give --secure DIR or --config FILE, not both")
        router_file = str(identity_file(args.secure, "router")) if args.secure else args.zenoh_config
        if args.secure:  # fail before any process starts, naming the missing identity
            for name in ["allocator", "learner"] + [r for r in scenario.robot_ids if r not in args.skip_agent]:
                identity_file(args.secure, name)
            plain = [ep for ep in args.listen if not ep.startswith("tls/")]
            if plain:
                raise ConfigError(f"--listen {plain[0]}: with --secure the router listens on TLS only (tls/HOST:PORT)")
        check_exposure(args.listen, args.insecure)
    except ConfigError as exc:
        raise UserError(str(exc)) from exc
    output_dir(out)  # created and probed writable after every other check, before anything starts
    if args.connect:
        endpoints = list(args.connect)
        if args.listen or args.zenoh_config:
            log.warning("--connect given: no router started, --listen/--config ignored")
    else:
        # the children's endpoint: loopback, on a free port; TLS only when secured (no plaintext listener)
        local = f"{'tls' if args.secure else 'tcp'}/127.0.0.1:{free_tcp_port()}"
        endpoints = [local]
        listen = [local] + list(args.listen)
        if any(f.process == "router" for f in faults):
            argv = base + ["router"] + [a for ep in listen for a in ("--listen", ep)]
            argv += (
                ["--secure", args.secure]
                if args.secure
                else ["--config", args.zenoh_config]
                if args.zenoh_config
                else []
            )
            argv += (["--gossip-scouting"] if args.gossip_scouting else []) + (["--insecure"] if args.insecure else [])
            children["router"] = Child("router", argv, env)
            why = wait_ready([children["router"]], args.ready_timeout, stop)
            if why is not None:
                shutdown(list(children.values()), args.grace)
                raise UserError(f"cannot start the router on {listen}: {why}")
        else:
            import zenoh

            try:
                router = zenoh.open(zenoh_config("router", (), listen, router_file, gossip=args.gossip_scouting))
            except ConfigError as exc:
                raise UserError(str(exc)) from exc
            except Exception as exc:
                raise UserError(f"cannot start the router on {listen}: {str(exc).split(' at /')[0]}") from exc
        log.info(
            "router on %s%s%s",
            ", ".join(listen),
            " (mutual TLS, access control)" if args.secure else "",
            " (a child process: it has faults)" if "router" in children else "",
        )

    recorder = None  # the `rerun --save` process, with --record
    viewer = args.viewer
    url = args.rerun_url or (f"rerun+http://127.0.0.1:{args.grpc_port}/proxy" if args.rerun_connect else None)
    if url:
        viewer = "url"  # a viewer the user runs: stream to it, start none
    recording_id = f"{scenario.name}-{args.mode}-{uuid.uuid4().hex[:8]}"
    env["MRTA_RECORDING_ID"] = recording_id
    watch = runner = None
    status = 0
    try:
        if viewer == "native" and not _has_screen():
            log.warning("no screen (DISPLAY/WAYLAND_DISPLAY unset): serving the web viewer instead")
            viewer = "web"
        if viewer == "web":
            from mrta.run.viz import start_web_viewer

            url = start_web_viewer(args.grpc_port, args.web_port)
        elif viewer == "native":
            import rerun as rr

            rr.spawn(port=args.grpc_port, connect=False)
            url = f"rerun+http://127.0.0.1:{args.grpc_port}/proxy"

        if args.record:  # every process streams to a recorder, which writes one merged .rrd
            from mrta.run.viz import start_recorder

            recorder, rec_url = start_recorder(args.record, free_tcp_port())
            urls = [u for u in (url, rec_url) if u]
        else:
            urls = [url] if url else []
        if urls:
            env["MRTA_RERUN_URL"] = " ".join(urls)
        zargs = [a for ep in endpoints for a in ("--connect", ep)] + ["--team", args.team]
        if args.verbose:
            zargs.append("-v")

        def identity(name: str) -> list:  # each child with its own certificate and ACL subject
            return ["--secure", args.secure, "--name", name] if args.secure else []

        clock = ["--realtime"] if args.realtime else []

        # two stages: the learner and the agents together (they need nothing from each other), then the
        # allocator, which starts its steps once it sees the whole team (and the learner) alive
        first = []
        if args.mode == "robust":
            online = ["--online"] if args.online else []
            if args.online and args.refit_delay is not None:
                online += ["--refit-delay", str(args.refit_delay)]
            first.append(
                (
                    "learner",
                    base
                    + ["learner", "--scenario", scenario_file, "--seed", str(args.seed)]
                    + online
                    + clock
                    + zargs
                    + identity("learner"),
                )
            )
        elif args.online:
            log.info("baseline mode uses no disturbance model: no learner started")
        first += [
            (f"agent {rid}", base + ["agent", "--id", rid, "--scenario", scenario_file] + clock + zargs + identity(rid))
            for rid in scenario.robot_ids
            if rid not in args.skip_agent
        ]
        stages = [first]
        alloc = (
            base
            + [
                "allocator",
                "--scenario",
                scenario_file,
                "--mode",
                args.mode,
                "--seed",
                str(args.seed),
                "--out",
                str(out),
                "--recording-id",
                recording_id,
            ]
            + clock
            + zargs
            + identity("allocator")
        )
        if args.realtime:
            alloc += ["--schedule", args.schedule]
        if args.rt_priority is not None:
            alloc += ["--rt-priority", str(args.rt_priority)]
        if args.steps is not None:
            alloc += ["--steps", str(args.steps)]
        if args.online and args.mode == "robust" and not args.realtime:
            alloc += ["--psi-timeout", str(ONLINE_PSI_TIMEOUT)]
        for u in urls:
            alloc += ["--rerun-url", u]
        stages.append([("allocator", alloc)])
        if faults:
            try:
                watch = Watch(
                    endpoints,
                    args.team,
                    scenario.robot_ids,
                    args.realtime,
                    str(identity_file(args.secure, "viewer")) if args.secure else None,
                )
            except Exception as exc:
                raise UserError(f"the launcher's fault watch cannot connect to {endpoints}: {exc}") from exc
            runner = FaultRunner(faults, children, lock, watch, scenario.dt, stop)

        for stage in stages:
            started = [Child(name, argv, env) for name, argv in stage]
            with lock:
                children.update((c.name, c) for c in started)
            why = wait_ready(started, args.ready_timeout, stop)
            if why == "interrupted":
                break
            if why is not None:
                log.error("%s: stopping", why)
                status = 1
                break
        if status == 0 and "allocator" in children and children["allocator"].ready.is_set():
            log.info(
                "running%s%s: Ctrl-C to stop",
                f" (viewer: {url})" if url else "",
                f", {len(faults)} scripted faults" if faults else "",
            )
            if runner is not None:
                runner.start()
            progress = _watch_progress(router, args.team, f"{scenario.name} {args.mode}", args.steps or scenario.steps)
            reported = set()
            while not stop.is_set():
                stop.wait(0.1)
                with lock:  # a fault's kill or restart happens under this lock: this view is consistent
                    if runner is not None and runner.ended_run_at is not None:
                        settled = time.monotonic() >= runner.ended_run_at + SETTLE
                        if settled and (runner.done.is_set() or not args.realtime):
                            log.info("a fault ended the run: stopping")
                            break
                        continue
                    allocator = children["allocator"]
                    if not allocator.running:
                        if allocator.proc.returncode != 0:
                            log.error("the allocator exited with status %s", allocator.proc.returncode)
                            status = 1
                        break
                    for c in children.values():
                        if c is not allocator and not c.running and c.proc not in reported:
                            reported.add(c.proc)
                            if runner is None or not runner.killed(c.name):
                                log.warning("%s exited with status %s", c.name, c.proc.returncode)
            if progress is not None:
                progress[1].undeclare()
                progress[0].close()
    finally:
        t0 = time.monotonic()
        if runner is not None:
            runner.halt.set()
            if runner.is_alive():
                runner.join(2.0)  # it continues what it stopped
        with lock:
            # the allocator first: it writes the outputs while the rest stops; a router child last
            order = sorted(children.values(), key=lambda c: (c.name != "allocator", c.name == "router"))
        killed = {c.name for c in order if runner is not None and runner.killed(c.name)}
        bad = shutdown(order, args.grace, force=forced)
        for name, why in bad:
            if name in killed:
                continue
            if why == "killed":
                log.warning(
                    "%s killed (%s)", name, "a second Ctrl-C" if forced.is_set() else f"not stopped in {args.grace:g} s"
                )
            else:
                log.warning("%s exited with status %s", name, why)
        if children:
            log.info("all %d processes stopped in %.2f s", len(children), time.monotonic() - t0)
        if recorder is not None:  # after the children: their last logs are in
            from mrta.run.viz import stop_recorder

            stop_recorder(recorder)
            _note_recording(out / "summary.json", args.record)
        if watch is not None:
            if runner is not None and any(a is not None for a in runner.at):
                _report_faults(runner, children, scenario.robot_ids, args.realtime, out, scenario, log)
            watch.close()
        if router is not None:
            router.close()
    if viewer == "web" and url and status == 0 and not stop.is_set() and sys.stdin.isatty():
        log.info("the run is over; the web viewer keeps serving: Ctrl-C to quit")
        stop.wait()
    if viewer == "web":
        from mrta.run.viz import stop_web_viewers

        stop_web_viewers()
    if (out / "summary.json").exists():
        print(f"outputs in {out}/", flush=True)
    return status


def _watch_progress(router, team: str, label: str, steps: int):
    """(RunProgress, subscriber) counting the allocator's Allocation messages (one per step) on the
    launcher's own router session; None when the launcher runs no router (--connect)."""
    if router is None:
        return None
    from mrta.run.progress import RunProgress
    from mrta.wire import Keys

    progress = RunProgress(label, steps)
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


def add_commands(sub) -> None:
    """`mrta router` and `mrta launch`."""
    from mrta.run.args import SCENARIO_HELP, add_online_args, add_rerun_args
    from mrta.wire.process import add_rt_priority_arg
    from mrta.wire.session import add_zenoh_args, add_zenoh_flags

    p = sub.add_parser("router", help="a zenoh router (a Python session in router mode)")
    add_zenoh_args(p, default_mode="router")
    p.add_argument("--name", default="router", help="the identity --secure DIR picks (default: router)")
    add_rt_priority_arg(p, "the router")
    p.set_defaults(func=_cmd_router)

    p = sub.add_parser(
        "launch",
        help="the whole distributed system from one scenario file",
        description="The whole distributed system from one scenario file.",
        epilog=FAULTS_HELP,
    )
    p.add_argument("scenario", help=SCENARIO_HELP)
    p.add_argument("--mode", choices=("robust", "baseline"), default="robust", help="the allocator's")
    p.add_argument("--realtime", action="store_true", help="every process on its own clock (default: lock-step)")
    p.add_argument(
        "--schedule",
        choices=SCHEDULES,
        default=SCHEDULE,
        help="--realtime: the allocator's schedule (`mrta allocator --schedule`): event (default) or free",
    )
    add_rt_priority_arg(
        p,
        "the allocator (`mrta allocator --rt-priority`; the router runs in this process: "
        "`mrta router --rt-priority` for it)",
    )
    add_online_args(
        p,
        "the learner learns the disturbances while the team works (lock-step: on the step "
        "schedule of `mrta run --online`, the same trace; --realtime: refits on a timer)",
    )
    g = p.add_argument_group(
        "rerun (--connect is the zenoh router's here; --rerun-connect/--rerun-url name a running viewer)"
    )
    g.add_argument(
        "--viewer",
        choices=("web", "native", "none"),
        default="web",
        help="web: the Rerun web viewer on loopback (default; at a terminal it keeps serving "
        "after the run until Ctrl-C); native: the desktop viewer",
    )
    g.add_argument(
        "--serve", "--serve-web", dest="viewer", action="store_const", const="web", help="the web viewer (the default)"
    )
    g.add_argument("--headless", dest="viewer", action="store_const", const="none", help="no viewer")
    add_rerun_args(
        g,
        "stream to the viewer running at --grpc-port (a local `rerun`) and start none",
        "stream to this running viewer and start none",
    )
    g.add_argument(
        "--record",
        "--save",
        dest="record",
        default=None,
        metavar="FILE",
        help="save the live recording of every process (allocator, robots, learner) to FILE (.rrd)",
    )
    p.add_argument("--out", default=None, help="output directory (default out/<scenario>)")
    p.add_argument("--seed", type=SEED, default=0)
    p.add_argument("--steps", type=STEPS, default=None, help="stop after N steps (default: the scenario's duration)")
    p.add_argument(
        "--faults",
        default=None,
        metavar="FILE",
        help="perform the [[faults]] of this TOML file (instead of the scenario's own); see below",
    )
    p.add_argument(
        "--skip-agent",
        action="append",
        default=[],
        metavar="ID",
        help="do not start this robot here (it runs on another machine); repeatable",
    )
    p.add_argument("--web-port", type=PORT, default=9090, help="web viewer HTTP port (loopback)")
    p.add_argument("--grpc-port", type=PORT, default=9876, help="Rerun gRPC port (loopback)")
    p.add_argument(
        "--grace",
        type=seconds(),
        default=GRACE,
        metavar="S",
        help="after the stop (SIGTERM), kill a child still running after this long",
    )
    p.add_argument(
        "--ready-timeout",
        type=seconds(),
        default=READY_TIMEOUT,
        metavar="S",
        help="give up when a child is not ready within this long",
    )
    add_zenoh_flags(
        p.add_argument_group("zenoh"),
        {
            "connect": "use this router instead of starting one (repeatable)",
            "listen": "the started router also listens here for other hosts: tls/0.0.0.0:7447 with --secure "
            "(plaintext tcp/0.0.0.0:7447 needs --insecure)",
            "config": "zenoh JSON5 config file, the base of the started router's (mrta's required settings "
            "merged in, a contradiction is an error)",
            "secure": "run secured with the identities of `mrta secure init DIR`: the router on TLS only "
            "(mutual TLS, the ACL of DIR/router.json5), each child with its own certificate",
            "insecure": "allow a plaintext --listen endpoint reachable from other hosts",
            "gossip_scouting": "gossip in the started router (for peers that meet through it)",
        },
    )
    p.add_argument("--team", default="default", help="team id: keys live under mrta/<team>/")
    p.add_argument("--verbose", "-v", action="store_true")
    p.set_defaults(func=_cmd_launch)
