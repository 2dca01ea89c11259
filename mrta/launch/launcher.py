"""`mrta launch`: the distributed system from one file, as a plan (mrta/launch/plan.py) and its runner.

The process graph in one place: a router (a zenoh session in router mode inside the launcher, on a free
loopback port, plus any --listen endpoint for agents on other machines), then the learner (robust mode) and
one agent per robot together, then the allocator, each `mrta <command> --connect tcp/127.0.0.1:PORT` awaited
by its "ready" line; `--print` prints these commands and starts nothing. With `--secure DIR` the router
listens on TLS only with DIR/router.json5's mutual TLS and access control, and each child runs with its own
identity; a plaintext --listen endpoint other hosts can reach is refused unless --insecure. The allocator
streams into one live Rerun recording (MRTA_RERUN_URL, MRTA_RECORDING_ID in every child's environment) and
writes its outputs into --out. When it exits, or on Ctrl-C, every child gets SIGTERM and is killed after
--grace seconds or a second Ctrl-C (mrta/launch/supervisor.py). Scripted faults: mrta/launch/faults.py.
"""

from __future__ import annotations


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


def _check(args, scenario) -> None:
    """The launch's arguments against the scenario and the security settings, before anything starts."""
    from mrta.errors import UserError
    from mrta.wire.session import ConfigError, check_exposure, identity_file

    if args.steps is not None and args.steps <= 0:
        raise UserError("--steps must be > 0")
    unknown = [r for r in args.skip_agent if r not in scenario.robot_ids]
    if unknown:
        raise UserError(f"--skip-agent {unknown[0]}: not a robot of {scenario.name}")
    try:
        if args.secure and args.zenoh_config:
            raise ConfigError("give --secure DIR or --config FILE, not both")
        if args.secure:  # fail before any process starts, naming the missing identity
            for name in ["allocator", "learner"] + [r for r in scenario.robot_ids if r not in args.skip_agent]:
                identity_file(args.secure, name)
            plain = [ep for ep in args.listen if not ep.startswith("tls/")]
            if plain:
                raise ConfigError(f"--listen {plain[0]}: with --secure the router listens on TLS only (tls/HOST:PORT)")
        check_exposure(args.listen, args.insecure)
    except ConfigError as exc:
        raise UserError(str(exc)) from exc


def _endpoints(args, log) -> tuple[list, list]:
    """(the children's endpoints, the router's listen endpoints: empty with --connect, no router started)."""
    from mrta.wire.session import free_tcp_port

    if args.connect:
        if args.listen or args.zenoh_config:
            log.warning("--connect given: no router started, --listen/--config ignored")
        return list(args.connect), []
    # the children's endpoint: loopback, on a free port; TLS only when secured (no plaintext listener)
    local = f"{'tls' if args.secure else 'tcp'}/127.0.0.1:{free_tcp_port()}"
    return [local], [local] + list(args.listen)


def cmd_launch(args) -> int:
    import uuid
    from pathlib import Path

    from mrta.config import load_scenario
    from mrta.launch.plan import plan_from_args
    from mrta.launch.runner import run_launch, viewer_url
    from mrta.run.outputs import output_dir
    from mrta.wire.process import log_level, setup_logging

    log = setup_logging("launch", log_level(args))
    scenario = load_scenario(args.scenario)  # a ScenarioError is a UserError: one line, status 2
    _check(args, scenario)
    faults = _fault_plan(args, scenario, log)
    if not args.print:  # created and probed writable after every other check, before anything starts
        output_dir(Path(args.out) if args.out else Path("out") / scenario.name)
    if args.online and args.mode != "robust":
        log.info("baseline mode uses no disturbance model: no learner started")
    endpoints, listen = _endpoints(args, log)
    recording_id = f"{scenario.name}-{args.mode}-{uuid.uuid4().hex[:8]}"
    if args.print:  # the commands, for a person who starts them on several hosts; no viewer, no recorder
        url = viewer_url(args)
        plan = plan_from_args(args, scenario, endpoints, listen, recording_id, [url] if url else [])
        print("\n".join(plan.commands()), flush=True)
        return 0
    return run_launch(args, scenario, faults, endpoints, listen, recording_id, log)
