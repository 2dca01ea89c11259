"""`mrta router` and `mrta launch`: the distributed system from one file (the nodes' own commands: agents/command.py,
allocator/node/command.py, learner/node.py).

    mrta router   [--secure DIR | --config FILE] [--listen tls/0.0.0.0:7447] [--connect tls/OTHER:7447]
    mrta launch   exp1 [--mode robust|baseline] [--realtime] [--online] [--viewer web|native|none]
                  [--record FILE] [--out DIR] [--steps N] [--skip-agent ID ...] [--listen EP]
                  [--secure DIR] [--insecure]

`launch` is the process graph in one place: a router (a zenoh session in router
mode inside the launcher, on a free loopback port, plus any --listen endpoint so
agents on other machines can join), then the learner (robust mode) and one agent
per robot together, then the allocator, each `python -m mrta.cli <command>
--connect tcp/127.0.0.1:PORT` and awaited by its "ready" line. With `--secure DIR`
(`mrta secure init`) the router listens on TLS only (tls/127.0.0.1:PORT, no
plaintext listener) with DIR/router.json5's mutual TLS and access control, and
each child runs with `--secure DIR --name <its identity>`. A plaintext --listen
endpoint other hosts can reach is refused unless --insecure.
The allocator streams the run into one live Rerun recording (the viewer's gRPC
URL and the recording id are also in every child's environment as
MRTA_RERUN_URL / MRTA_RECORDING_ID) and writes trace.csv and summary.json
(plus plots and recording.rrd when not interrupted) into --out. When the
allocator exits, or on Ctrl-C, every child gets SIGINT; a child still running
after --grace seconds (2) is killed, and that is reported. Children run in
their own process groups (a terminal's Ctrl-C reaches the launcher only); agents
and the allocator stop by themselves if the launcher dies (MRTA_LAUNCHER_PID,
mrta/wire/process.py); the children are started and stopped by mrta/launch/supervisor.py.

Imports stay inside the command functions so `mrta --help` stays fast.
"""
from __future__ import annotations

import argparse
import json
import sys

from mrta.launch.supervisor import GRACE

READY_TIMEOUT = 180.0  # s for a child's "ready" line (a learner may train its a-priori GPs first)


# --- router -------------------------------------------------------------------------------

def _cmd_router(args) -> int:
    import zenoh

    from mrta.errors import UserError
    from mrta.wire.process import DEFAULT_ROUTER, say_ready, stop_event
    from mrta.wire.session import config_from_args, listen_endpoints

    try:  # the file's endpoints are kept; with neither --listen nor a file's: DEFAULT_ROUTER (loopback)
        conf = config_from_args(args, default_listen=[DEFAULT_ROUTER])
    except ValueError as exc:
        raise UserError(str(exc)) from exc
    mode = json.loads(conf.get_json("mode"))
    if mode != "router":
        raise UserError(f"mrta router: the session mode is {mode!r}; it must be router "
                        "(use --connect to link to other routers)")
    listen = listen_endpoints(conf)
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


def _cmd_launch(args) -> int:
    import os
    import time
    import uuid
    from pathlib import Path

    from mrta.config import load_scenario, resolve_path
    from mrta.errors import UserError
    from mrta.launch.supervisor import Child, shutdown, wait_ready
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
    out = Path(args.out) if args.out else Path("out") / scenario.name
    stop = stop_event()

    router = None
    try:
        if args.secure and args.zenoh_config:
            raise ConfigError("give --secure DIR or --config FILE, not both")
        router_file = str(identity_file(args.secure, "router")) if args.secure else args.zenoh_config
        if args.secure:  # fail before any process starts, naming the missing identity
            for name in ["allocator", "learner"] + [r for r in scenario.robot_ids if r not in args.skip_agent]:
                identity_file(args.secure, name)
            plain = [ep for ep in args.listen if not ep.startswith("tls/")]
            if plain:
                raise ConfigError(f"--listen {plain[0]}: with --secure the router listens on TLS only "
                                  "(tls/HOST:PORT)")
        check_exposure(args.listen, args.insecure)
    except ConfigError as exc:
        raise UserError(str(exc)) from exc
    if args.connect:
        endpoints = list(args.connect)
        if args.listen or args.zenoh_config:
            log.warning("--connect given: no router started, --listen/--config ignored")
    else:
        import zenoh

        # the children's endpoint: loopback, on a free port; TLS only when secured (no plaintext listener)
        local = f"{'tls' if args.secure else 'tcp'}/127.0.0.1:{free_tcp_port()}"
        endpoints = [local]
        listen = [local] + list(args.listen)
        try:
            router = zenoh.open(zenoh_config("router", (), listen, router_file, gossip=args.gossip_scouting))
        except ConfigError as exc:
            raise UserError(str(exc)) from exc
        except Exception as exc:  # noqa: BLE001 - zenoh.ZError: a taken port, a bad endpoint or file
            raise UserError(f"cannot start the router on {listen}: {str(exc).split(' at /')[0]}") from exc
        log.info("router on %s%s", ", ".join(listen), " (mutual TLS, access control)" if args.secure else "")

    recorder = None  # the `rerun --save` process, with --record
    viewer, url = args.viewer, args.rerun_url
    if url:
        viewer = "url"  # a viewer the user runs: stream to it, start none
    recording_id = f"{scenario.name}-{args.mode}-{uuid.uuid4().hex[:8]}"
    children: list = []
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

        env = dict(os.environ, OPENBLAS_NUM_THREADS="1", PYTHONUNBUFFERED="1", MPLBACKEND="Agg",
                   **{PARENT_ENV: str(os.getpid()), "MRTA_RECORDING_ID": recording_id})
        if args.record:  # every process streams to a recorder, which writes one merged .rrd
            from mrta.run.viz import start_recorder

            recorder, rec_url = start_recorder(args.record, free_tcp_port())
            urls = [u for u in (url, rec_url) if u]
        else:
            urls = [url] if url else []
        if urls:
            env["MRTA_RERUN_URL"] = " ".join(urls)
        base = [sys.executable, "-m", "mrta.cli"]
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
            first.append(("learner", base + ["learner", "--scenario", scenario_file, "--seed", str(args.seed)]
                          + (["--online"] if args.online else []) + zargs + identity("learner")))
        elif args.online:
            log.info("baseline mode uses no disturbance model: no learner started")
        first += [(f"agent {rid}", base + ["agent", "--id", rid, "--scenario", scenario_file] + clock + zargs
                   + identity(rid)) for rid in scenario.robot_ids if rid not in args.skip_agent]
        stages = [first]
        alloc = base + ["allocator", "--scenario", scenario_file, "--mode", args.mode, "--seed", str(args.seed),
                        "--out", str(out), "--recording-id", recording_id] + clock + zargs + identity("allocator")
        if args.steps is not None:
            alloc += ["--steps", str(args.steps)]
        for u in urls:
            alloc += ["--rerun-url", u]
        stages.append([("allocator", alloc)])

        for stage in stages:
            started = [Child(name, argv, env) for name, argv in stage]
            children += started
            why = wait_ready(started, args.ready_timeout, stop)
            if why == "interrupted":
                break
            if why is not None:
                log.error("%s: stopping", why)
                status = 1
                break
        allocator = next((c for c in children if c.name == "allocator"), None)
        if status == 0 and allocator is not None and allocator.ready.is_set():
            log.info("running%s: Ctrl-C to stop", f" (viewer: {url})" if url else "")
            progress = _watch_progress(router, args.team, f"{scenario.name} {args.mode}",
                                       args.steps or scenario.steps)
            while allocator.running and not stop.is_set():
                stop.wait(0.1)
                for c in children:
                    if c is not allocator and not c.running and not getattr(c, "_reported", False):
                        c._reported = True
                        log.warning("%s exited with status %s", c.name, c.proc.returncode)
            if progress is not None:
                progress[1].undeclare()
                progress[0].close()
            if not allocator.running and allocator.proc.returncode != 0:
                log.error("the allocator exited with status %s", allocator.proc.returncode)
                status = 1
    finally:
        t0 = time.monotonic()
        # the allocator first: it writes the outputs while the rest stops
        order = sorted(children, key=lambda c: c.name != "allocator")
        bad = shutdown(order, args.grace)
        for name, why in bad:
            if why == "killed":
                log.warning("%s did not exit within %.3g s of SIGINT: killed", name, args.grace)
            else:
                log.warning("%s exited with status %s", name, why)
        if children:
            log.info("all %d processes stopped in %.2f s", len(children), time.monotonic() - t0)
        if recorder is not None:  # after the children: their last logs are in
            from mrta.run.viz import stop_recorder

            stop_recorder(recorder)
            _note_recording(out / "summary.json", args.record)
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
    from mrta.wire.session import add_zenoh_args

    p = sub.add_parser("router", help="a zenoh router (a Python session in router mode)")
    add_zenoh_args(p, default_mode="router")
    p.add_argument("--name", default="router", help="the identity --secure DIR picks (default: router)")
    p.set_defaults(func=_cmd_router)

    p = sub.add_parser("launch", help="the whole distributed system from one scenario file")
    p.add_argument("scenario", help="scenario TOML file, or a name in deploy/scenarios (exp1, exp2)")
    p.add_argument("--mode", choices=("robust", "baseline"), default="robust")
    p.add_argument("--realtime", action="store_true", help="every process on its own clock (default: lock-step)")
    p.add_argument("--online", action="store_true", help="the learner learns the disturbances while the team works")
    g = p.add_argument_group("rerun (its script_add_args flags; --connect is the zenoh router's here, so "
                             "--rerun-url names a running viewer)")
    g.add_argument("--viewer", choices=("web", "native", "none"), default="web",
                   help="web: the Rerun web viewer on loopback (default; at a terminal it keeps serving "
                        "after the run until Ctrl-C); native: the desktop viewer")
    g.add_argument("--serve", "--serve-web", dest="viewer", action="store_const", const="web",
                   help="the web viewer (the default)")
    g.add_argument("--headless", dest="viewer", action="store_const", const="none", help="no viewer")
    g.add_argument("--rerun-url", "--url", dest="rerun_url", default=None, metavar="URL",
                   help="stream to this running viewer (e.g. rerun+http://127.0.0.1:9876/proxy) and start none")
    g.add_argument("--record", "--save", dest="record", default=None, metavar="FILE",
                   help="save the live recording of every process (allocator, robots, learner) to FILE (.rrd)")
    p.add_argument("--out", default=None, help="output directory (default out/<scenario>)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--steps", type=int, default=None, help="stop after N steps (default: the scenario's duration)")
    p.add_argument("--skip-agent", action="append", default=[], metavar="ID",
                   help="do not start this robot here (it runs on another machine); repeatable")
    p.add_argument("--web-port", type=int, default=9090, help="web viewer HTTP port (loopback)")
    p.add_argument("--grpc-port", type=int, default=9876, help="Rerun gRPC port (loopback)")
    p.add_argument("--grace", type=float, default=GRACE, metavar="S",
                   help="after SIGINT, kill a child still running after this long")
    p.add_argument("--ready-timeout", type=float, default=READY_TIMEOUT, metavar="S",
                   help="give up when a child is not ready within this long")
    g = p.add_argument_group("zenoh")
    g.add_argument("--connect", "-e", action="append", default=[], metavar="ENDPOINT",
                   help="use this router instead of starting one (repeatable)")
    g.add_argument("--listen", "-l", action="append", default=[], metavar="ENDPOINT",
                   help="the started router also listens here for other hosts: tls/0.0.0.0:7447 with --secure "
                        "(plaintext tcp/0.0.0.0:7447 needs --insecure)")
    g.add_argument("--config", "-c", dest="zenoh_config", metavar="FILE",
                   help="zenoh JSON5 config file, the base of the started router's (mrta's required settings "
                        "merged in, a contradiction is an error)")
    g.add_argument("--secure", metavar="DIR", default=None,
                   help="run secured with the identities of `mrta secure init DIR`: the router on TLS only "
                        "(mutual TLS, the ACL of DIR/router.json5), each child with its own certificate")
    g.add_argument("--insecure", action="store_true",
                   help="allow a plaintext --listen endpoint reachable from other hosts")
    g.add_argument("--gossip-scouting", action=argparse.BooleanOptionalAction, default=False,
                   help="gossip in the started router (for peers that meet through it)")
    p.add_argument("--team", default="default", help="team id: keys live under mrta/<team>/")
    p.add_argument("--verbose", "-v", action="store_true")
    p.set_defaults(func=_cmd_launch)
