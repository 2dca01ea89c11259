"""`mrta router`: a zenoh router as a Python session in router mode (the launcher runs the same in its own process)."""

from __future__ import annotations

import json
import logging
import threading
import time

log = logging.getLogger("mrta.router")
# s a busy port is retried: a router killed with clients leaves its port's connections in TIME_WAIT (60 s on
# Linux) and zenoh binds without SO_REUSEADDR, so a restart on the same port is refused until they expire
BIND_WAIT = 90.0
BUSY = "Address already in use"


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
    session = open_retrying(lambda: zenoh.open(conf), stop, BIND_WAIT)
    if session is None:  # stopped while the port was busy
        return 0
    with session:
        say_ready(f"router ready on {', '.join(listen)}")
        stop.wait()
    return 0


def open_retrying(open_session, stop: threading.Event, wait: float):
    """open_session() (a zenoh session), retried with backoff for up to `wait` s while its port is busy; None if
    `stop` is set meanwhile; UserError for any other zenoh error, or a port still busy after `wait` s."""
    import zenoh

    from mrta.errors import UserError

    deadline, pause = time.monotonic() + wait, 0.1
    while True:
        try:
            return open_session()
        except zenoh.ZError as exc:
            why = f"zenoh: {str(exc).split(' at /')[0]}"
            if BUSY not in str(exc) or time.monotonic() + pause > deadline:
                raise UserError(why) from exc
            if pause == 0.1:  # once: the retries are silent
                log.warning("%s: retrying for up to %g s (the port's old connections may still be closing)", why, wait)
        if stop.wait(pause):
            return None
        pause = min(2 * pause, 2.0)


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
