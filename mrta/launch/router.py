"""`mrta router`: a zenoh router as a Python session in router mode (the launcher runs the same in its own process)."""

from __future__ import annotations

import json


def cmd_router(args) -> int:
    import zenoh

    from mrta.errors import UserError
    from mrta.wire.process import DEFAULT_ROUTER, apply_rt_priority, log_level, say_ready, setup_logging, stop_event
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
    if args.budgets:
        _add_budgets(conf, args.budgets, args.team)
    listen = listen_endpoints(conf)
    apply_rt_priority(
        args.rt_priority, setup_logging("router", log_level(args))
    )  # first: every thread after it inherits it
    stop = stop_event()
    try:
        with zenoh.open(conf):
            say_ready(f"router ready on {', '.join(listen)}")
            stop.wait()
    except zenoh.ZError as exc:
        raise UserError(f"zenoh: {str(exc).split(' at /')[0]}") from exc
    return 0


def _add_budgets(conf, scenario_file: str, team: str) -> None:
    """The robots' key budgets (mrta.wire.keys.router_budgets: any robot id, the scenario's Psi) as the router's
    zenoh downsampling; UserError when the router links to other routers (their links carry many robots)."""
    from mrta.config import load_scenario
    from mrta.errors import UserError
    from mrta.wire import Keys, WireError
    from mrta.wire.keys import router_budgets

    connect = json.loads(conf.get_json("connect/endpoints"))
    if isinstance(connect, dict):
        connect = connect.get("router") or []
    if connect:  # a link to another router carries all its robots: one link's budget would cut them
        raise UserError(
            f"--budgets: this router links to other routers ({', '.join(connect)}); budget the routers the robots "
            "connect to, not the links between routers"
        )
    sc = load_scenario(scenario_file)
    try:
        keys = Keys(team)
    except WireError as exc:
        raise UserError(f"--team: {exc}") from None
    conf.insert_json5("downsampling", json.dumps(router_budgets(keys, sc.robot_ids, sc.dt)))
