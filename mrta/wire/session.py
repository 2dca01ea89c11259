"""Zenoh session configuration shared by every mrta process (zenoh-examples style).

    parser = argparse.ArgumentParser(); add_zenoh_args(parser)
    args = parser.parse_args()
    with zenoh.open(config_from_args(args)) as session: ...

Scouting is off unless asked for (multicast would make test runs on one machine find each other), so
endpoints are always explicit. `--config FILE` is the base: the settings mrta relies on (docs/protocol.md
sec. 6: scouting as the flags say, deep send queues, QoS on, the transport timeouts) are merged into it,
its mode and endpoints are kept unless a flag gives them, and a file value that contradicts a required one
is an error naming the key. `--secure DIR` is `--config DIR/<name>.json5` (mrta/secure/). The default
mode is client: with zenoh >= 1.9 two peers that meet only through a router hear nothing from each other
unless gossip is on in all three, while a client pointed at a router just works and one with no router
fails loudly at open (docs/protocol.md sec. 7).
"""

from __future__ import annotations

import argparse
import ipaddress
import json
import os
import random
import socket
from collections.abc import Callable, Iterable
from typing import Any

import zenoh

from mrta.wire import ENCODING, QOS
from mrta.wire.identity import ConfigError as ConfigError
from mrta.wire.identity import config_file_of as config_file_of
from mrta.wire.identity import identity_file as identity_file
from mrta.wire.identity import read_config as read_config

MODES = ("peer", "client", "router")
DEFAULT_MODE = "client"
PLAINTEXT = ("tcp", "udp", "ws")  # link protocols without encryption or authentication


# Each zenoh flag's spelling and type, in one place; its help is the command's own (mrta launch's differ).
ZENOH_FLAGS: dict[str, tuple[tuple[str, ...], dict[str, Any]]] = {
    "connect": (("--connect", "-e"), dict(action="append", default=[], metavar="ENDPOINT")),
    "listen": (("--listen", "-l"), dict(action="append", default=[], metavar="ENDPOINT")),
    "config": (("--config", "-c"), dict(dest="zenoh_config", metavar="FILE")),
    "secure": (("--secure",), dict(metavar="DIR", default=None)),
    "insecure": (("--insecure",), dict(action="store_true")),
    "multicast_scouting": (("--multicast-scouting",), dict(action=argparse.BooleanOptionalAction, default=False)),
    "gossip_scouting": (("--gossip-scouting",), dict(action=argparse.BooleanOptionalAction, default=False)),
}


def add_zenoh_flags(group: argparse._ActionsContainer, helps: dict[str, str]) -> None:
    """Add the ZENOH_FLAGS named by `helps` (flag name -> its help), in that order."""
    for name, text in helps.items():
        flags, kw = ZENOH_FLAGS[name]
        group.add_argument(*flags, help=text, **kw)


def add_zenoh_args(parser: argparse.ArgumentParser, default_mode: str = DEFAULT_MODE) -> argparse.ArgumentParser:
    """Add --zenoh-mode, --connect/--listen/--config, --secure/--insecure and the scouting switches.

    The session mode is `--zenoh-mode` in every command (`--mode` is robust|baseline, in `run`,
    `launch` and `allocator`). Its default is None: the file's mode, else `default_mode` (resolved
    in `config_from_args`).
    """
    g = parser.add_argument_group("zenoh")
    g.add_argument(
        "--zenoh-mode",
        dest="zenoh_mode",
        choices=MODES,
        default=None,
        metavar="{peer,client,router}",
        help=f"zenoh session mode (default: the --config file's, else {default_mode})",
    )
    parser.set_defaults(default_zenoh_mode=default_mode)
    add_zenoh_flags(
        g,
        {
            "connect": "endpoint to connect to, e.g. tcp/127.0.0.1:7447 (repeatable; replaces the file's)",
            "listen": "endpoint to listen on, e.g. tls/0.0.0.0:7447 (repeatable; replaces the file's); "
            "plaintext beyond loopback needs --insecure",
            "config": "zenoh JSON5 config file, the base: mrta's required settings are merged in "
            "(a contradiction is an error); its mode and endpoints hold unless a flag gives them",
            "secure": "the identity DIR/<name>.json5 written by `mrta secure init` (mutual TLS, ACL)",
            "insecure": "allow a plaintext --listen endpoint reachable from other hosts",
            "multicast_scouting": "UDP multicast discovery (default: off)",
            "gossip_scouting": "gossip discovery; needed for peers that meet only via a router (default: off)",
        },
    )
    return parser


TX_QUEUE_SIZE = {
    "control": 2,
    "real_time": 16,
    "interactive_high": 16,
    "interactive_low": 16,
    "data_high": 16,
    "data": 16,
    "data_low": 16,
    "background": 16,
}

# Transport settings every mrta session gets (required_settings; a config file's own value wins;
# keys checked against zenoh 1.10.2's DEFAULT_CONFIG). A peer that stops reading (SIGSTOPped, partitioned)
# must not stall the others: its link's queue fills and
# - congestion control DROP (everything in real time) waits at most `wait_before_drop` per
#   message for room, then drops it for that peer only: 1 ms by default, paid per message by
#   whoever forwards to the stalled peer (the router), which for a recorder of mrta/<team>/**
#   is every message of the team; 100 us keeps a 32-robot step's ~70 messages well inside one
#   period (docs/performance.md sec. 3). Healthy links never wait: 16 batches per priority (TX_QUEUE_SIZE) hold a step's commands;
# - congestion control BLOCK (lock-step) waits up to `wait_before_close`, then closes that link:
#   2 s instead of 5 s, the longest a lock-step team pauses for a peer that stopped reading;
# - the lease: a peer silent for 3 s (partitioned, frozen) is dropped, its liveliness tokens
#   deleted, instead of after 10 s; keep-alives go every lease / 4 = 0.75 s from zenoh's own
#   threads, so a busy Python process keeps its session.
TRANSPORT = {
    "transport/link/tx/queue/congestion_control/drop/wait_before_drop": 100,  # us
    "transport/link/tx/queue/congestion_control/block/wait_before_close": 2_000_000,  # us
    "transport/link/tx/lease": 3000,  # ms
    "transport/link/tx/keep_alive": 4,
}


# A router's TLS listener. zenoh's accept loop sleeps 100 ms after every failed TLS handshake (zenoh issue
# 2685, open), so anyone reaching the port with ~10 connect-and-close a second holds back every new session:
# no setting lifts that (docs/deploy.md sec. 8 gives the per-source rate limit that does, mrta.secure.firewall).
# What the settings do bound: a connection that never completes its TLS handshake is dropped after 3 s, not
# 10 (tls_handshake_timeout_ms, an endpoint option), and a TLS link of an identity that then never opens its
# zenoh session holds one of the `accept_pending` places for 5 s, not 10 (accept_timeout).
TLS_HANDSHAKE_TIMEOUT_MS = 3000
ROUTER_TRANSPORT = {"transport/unicast/accept_timeout": 5000}  # ms


def router_endpoint(endpoint: str) -> str:
    """A listen endpoint with the router's TLS handshake timeout, unless it names one itself."""
    if not endpoint.startswith("tls/") or "tls_handshake_timeout_ms=" in endpoint:
        return endpoint
    sep = ";" if "#" in endpoint else "#"
    return f"{endpoint}{sep}tls_handshake_timeout_ms={TLS_HANDSHAKE_TIMEOUT_MS}"


def _at_least(required: dict[str, int]) -> Callable[[Any], bool]:
    return lambda v: isinstance(v, dict) and all(isinstance(v.get(k), int) and v[k] >= n for k, n in required.items())


def required_settings(multicast: bool = False, gossip: bool = False) -> dict[str, tuple[Any, Callable[[Any], bool]]]:
    """key -> (the value mrta writes, whether a file's own value satisfies it and is kept).

    The send queues: zenoh's default holds 2 batches per priority: an allocator putting one
    command per robot back to back lost the 3rd and later ones under CPU load (congestion
    control "drop"), and a robot whose watchdog then fires stops. 16 batches held every
    command in the fault tests; a file may ask for more, never fewer. QoS (priorities,
    express) is what wire.QOS relies on.
    """
    return {
        "scouting/multicast/enabled": (bool(multicast), lambda v: v is bool(multicast)),
        "scouting/gossip/enabled": (bool(gossip), lambda v: v is bool(gossip)),
        "transport/link/tx/queue/size": (TX_QUEUE_SIZE, _at_least(TX_QUEUE_SIZE)),
        "transport/unicast/qos/enabled": (True, lambda v: v is True),
        # no head-of-line stall from a peer that stops reading (TRANSPORT above); a file's own value is kept
        **{key: (value, lambda v: True) for key, value in TRANSPORT.items()},
    }


def _get(conf: zenoh.Config, key: str) -> Any:
    return json.loads(conf.get_json(key))


_DEFAULTS = None


def _default(key: str) -> Any:
    global _DEFAULTS
    if _DEFAULTS is None:
        _DEFAULTS = zenoh.Config()
    return _get(_DEFAULTS, key)


def _file_sets(conf: zenoh.Config, key: str) -> bool:
    """Whether the file gave `key` a value other than zenoh's default (the API cannot tell more)."""
    return bool(_get(conf, key) != _default(key))


def zenoh_config(
    mode: str | None = DEFAULT_MODE,
    connect: Iterable[str] = (),
    listen: Iterable[str] = (),
    config_file: str | None = None,
    multicast: bool = False,
    gossip: bool = False,
    *,
    default_mode: str = DEFAULT_MODE,
    default_listen: Iterable[str] = (),
) -> zenoh.Config:
    """A zenoh.Config: the file (if any) as the base, mode and endpoints from the arguments, REQUIRED merged in.

    `mode` None keeps the file's mode (else `default_mode`); empty endpoint lists keep the file's
    (`default_listen` stands in when neither gives listen endpoints: zenoh's own default for a
    router, tcp/[::]:7447, would listen on every interface). Raises ConfigError for an unknown
    mode, an unreadable file, or a file value that contradicts a required setting.
    """
    conf = read_config(config_file) if config_file else zenoh.Config()
    where = f"{config_file}: " if config_file else ""
    if mode is None:
        mode = _get(conf, "mode") or default_mode
    if mode not in MODES:
        raise ConfigError(f"{where}mode {mode!r} not in {MODES}")
    conf.insert_json5("mode", json.dumps(mode))
    if connect := list(connect):
        conf.insert_json5("connect/endpoints", json.dumps(connect))
    if listen := list(listen):
        conf.insert_json5("listen/endpoints", json.dumps(listen))
    elif (default_listen := list(default_listen)) and not _file_sets(conf, "listen/endpoints"):
        conf.insert_json5("listen/endpoints", json.dumps(default_listen))
    if mode == "router":
        conf.insert_json5("listen/endpoints", json.dumps([router_endpoint(e) for e in listen_endpoints(conf)]))
        for key, value in ROUTER_TRANSPORT.items():
            if not (config_file and _file_sets(conf, key)):
                conf.insert_json5(key, json.dumps(value))
    for key, (value, satisfies) in required_settings(multicast, gossip).items():
        if config_file and _file_sets(conf, key) and not satisfies(_get(conf, key)):
            raise ConfigError(
                f"{where}{key} = {json.dumps(_get(conf, key))} contradicts what mrta requires "
                f"({json.dumps(value)}); remove it from the file"
                + (
                    " or use the matching --multicast-scouting/--gossip-scouting flag"
                    if key.startswith("scouting/")
                    else ""
                )
            )
        if not (config_file and _file_sets(conf, key)):
            conf.insert_json5(key, json.dumps(value))
    return conf


def config_from_args(
    args: argparse.Namespace, name: str | None = None, *, default_listen: Iterable[str] = ()
) -> zenoh.Config:
    """The session config a command's flags ask for (add_zenoh_args), plaintext exposure checked."""
    conf = zenoh_config(
        args.zenoh_mode,
        args.connect,
        args.listen,
        config_file_of(args, name),
        multicast=args.multicast_scouting,
        gossip=args.gossip_scouting,
        default_mode=getattr(args, "default_zenoh_mode", DEFAULT_MODE),
        default_listen=default_listen,
    )
    check_exposure(listen_endpoints(conf), getattr(args, "insecure", False))
    return conf


def listen_endpoints(conf: zenoh.Config) -> list[str]:
    """The endpoints a session with `conf` listens on (zenoh's mode-dependent default resolved)."""
    eps = _get(conf, "listen/endpoints")
    if isinstance(eps, dict):
        eps = eps.get(_get(conf, "mode") or DEFAULT_MODE) or []
    return list(eps or [])


def _host(endpoint: str) -> tuple[str, str]:
    """(protocol, host) of an endpoint such as tcp/127.0.0.1:7447 or tls/[::1]:7447#iface=lo."""
    proto, _, rest = endpoint.partition("/")
    rest = rest.split("#")[0].split("?")[0]
    if rest.startswith("["):
        return proto, rest[1:].partition("]")[0]
    return proto, rest.rpartition(":")[0] if ":" in rest else rest


def is_loopback(endpoint: str) -> bool:
    host = _host(endpoint)[1]
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False  # a host name: it may resolve to anything


def check_exposure(listen: Iterable[str], insecure: bool = False) -> None:
    """Refuse a plaintext listener other hosts can reach unless --insecure says so (ConfigError)."""
    for ep in listen:
        if _host(ep)[0] in PLAINTEXT and not is_loopback(ep) and not insecure:
            raise ConfigError(
                f"--listen {ep}: plaintext reachable from other hosts; use --secure DIR "
                f"(mutual TLS, `mrta secure init`) or say --insecure to allow it"
            )


# free_tcp_port's ports: below Linux's ephemeral range (32768-60999), where every outgoing connection takes its
# local port, so a port found free is not taken by some client's connect() before its listener binds it; split
# between pytest-xdist workers (PYTEST_XDIST_WORKER=gwN, inherited by the processes a test starts), so two
# workers never pick the same one; and below the ROS 2 tests' DDS ports (7400 + 250 x domain id, ids 60..101).
PORT_RANGE = (12000, 22000)


def free_tcp_port() -> int:
    """A currently free loopback TCP port, random in this process's share of PORT_RANGE (for tests and the
    launcher's router; a port is racy by nature until its listener binds it: the range makes that window safe
    from outgoing connections and from the other test worker)."""
    lo, hi = PORT_RANGE
    worker = os.environ.get("PYTEST_XDIST_WORKER", "")
    count = int(os.environ.get("PYTEST_XDIST_WORKER_COUNT", "1") or 1)
    if worker.startswith("gw") and worker[2:].isdigit() and count > 1:
        share = (hi - lo) // count
        lo = lo + int(worker[2:]) % count * share
        hi = lo + share
    for _ in range(64):
        port = random.randrange(lo, hi)
        with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
            try:
                s.bind(("127.0.0.1", port))
            except OSError:
                continue
            return port
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:  # a crowded range: any free port
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def loopback_endpoint(port: int | None = None) -> str:
    return f"tcp/127.0.0.1:{free_tcp_port() if port is None else port}"


def open_router(
    listen: str | Iterable[str], connect: Iterable[str] = (), gossip: bool = False, config_file: str | None = None
) -> zenoh.Session:
    """A zenoh session in router mode: with no zenohd binary, this IS the router.

    Close it (or use it in a `with` block) like any session.
    """
    listen = [listen] if isinstance(listen, str) else list(listen)
    return zenoh.open(zenoh_config("router", connect, listen, config_file, gossip=gossip))


# zenoh's runtimes with one worker thread each (zenoh 1.x reads ZENOH_RUNTIME once, at the first session of the
# process): a process with one session and a few hundred messages a second (an agent) needs no more, and
# fewer threads hand a message over fewer times (a receiver's CPU per state: docs/performance.md sec. 2).
LEAN_RUNTIME = (
    "(app: (worker_threads: 1), acc: (worker_threads: 1), tx: (worker_threads: 1), "
    "rx: (worker_threads: 1), net: (worker_threads: 1))"
)
RUNTIME_ENV = "ZENOH_RUNTIME"


def lean_runtime() -> None:
    """Ask for LEAN_RUNTIME unless ZENOH_RUNTIME is set already. Call it before the process's first zenoh.open
    (later it changes nothing), in a program with one session: `mrta agent` does."""
    import os

    os.environ.setdefault(RUNTIME_ENV, LEAN_RUNTIME)


def keep_thread_state(pinned: set[int]) -> None:
    """In a direct zenoh callback (zenoh.handlers.Callback(f, indirect=False), run in zenoh's receive thread):
    keep the calling thread's Python thread state after the callback returns (once per thread; `pinned` holds
    the threads done).

    zenoh calls a direct callback from a thread Python did not start, and pyo3 makes a thread state for each
    call and frees it afterwards; one more PyGILState_Ensure, never released, keeps it (the GIL is still
    released after each call). What that saves per sample: docs/performance.md sec. 2."""
    import threading

    ident = threading.get_ident()
    if ident not in pinned:
        import ctypes  # at the first call only: an agent imports it only when it runs

        pinned.add(ident)
        ctypes.pythonapi.PyGILState_Ensure()


_CONGESTION = {"drop": zenoh.CongestionControl.DROP, "block": zenoh.CongestionControl.BLOCK}


def put_options(topic: str, lockstep: bool) -> dict[str, Any]:
    """kwargs for Session.put / Session.declare_publisher for a wire topic (wire.QOS)."""
    q = QOS["lockstep" if lockstep else "realtime"][topic]
    return dict(
        congestion_control=_CONGESTION[q.congestion],
        priority=getattr(zenoh.Priority, q.priority.upper()),
        express=q.express,
        encoding=zenoh.Encoding(ENCODING),
    )
