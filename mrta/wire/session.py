"""Zenoh session configuration shared by every mrta process (zenoh-examples style).

    parser = argparse.ArgumentParser(); add_zenoh_args(parser)
    args = parser.parse_args()
    with zenoh.open(config_from_args(args)) as session: ...

Scouting is OFF unless asked for: multicast scouting would make test runs on
one machine (and CI neighbours) find each other, and gossip makes peers dial
each other directly.  So endpoints are always explicit (`--connect/--listen`).

Topology with zenoh >= 1.9 (checked on 1.10.2): a router forwards between its
*clients* (and between a client and a peer), but two *peers* that reach each
other only through a router hear NOTHING from each other unless gossip
scouting is on in the router and both peers (gossip then makes them connect
directly; it is unicast, over the existing sessions, never multicast).  The
old `routing/router/peers_failover_brokering` option is gone.  Hence the
default mode here is "client": a process pointed at a router just works, and
a client with no reachable router fails loudly at open instead of sitting
alone.  (A peer opens even when nothing answers and retries in the background.)
"""

from __future__ import annotations

import argparse
import json
import socket
from typing import Iterable

import zenoh

from mrta.wire import ENCODING, QOS

MODES = ("peer", "client", "router")
DEFAULT_MODE = "client"


def add_zenoh_args(parser: argparse.ArgumentParser, mode_flag: str = "--mode",
                   default_mode: str = DEFAULT_MODE) -> argparse.ArgumentParser:
    """Add the session mode (`mode_flag`, dest zenoh_mode), --connect/--listen/--config and the scouting switches.

    A command whose --mode means something else (the allocator's robust|baseline) names the flag otherwise.
    """
    g = parser.add_argument_group("zenoh")
    short = ("-m",) if mode_flag == "--mode" else ()
    g.add_argument(mode_flag, *short, dest="zenoh_mode", choices=MODES, default=default_mode,
                   help=f"zenoh session mode (default {default_mode})")
    g.add_argument("--connect", "-e", action="append", default=[], metavar="ENDPOINT",
                   help="endpoint to connect to, e.g. tcp/127.0.0.1:7447 (repeatable)")
    g.add_argument("--listen", "-l", action="append", default=[], metavar="ENDPOINT",
                   help="endpoint to listen on, e.g. tcp/0.0.0.0:7447 (repeatable)")
    g.add_argument("--config", "-c", dest="zenoh_config", metavar="FILE",
                   help="zenoh JSON5 config file; the flags above override it")
    g.add_argument("--multicast-scouting", action=argparse.BooleanOptionalAction,
                   default=False, help="UDP multicast discovery (default: off)")
    g.add_argument("--gossip-scouting", action=argparse.BooleanOptionalAction, default=False,
                   help="gossip discovery; needed for peers that meet only via a router "
                        "(default: off)")
    return parser


TX_QUEUE_SIZE = {"control": 2, "real_time": 16, "interactive_high": 16, "interactive_low": 16,
                 "data_high": 16, "data": 16, "data_low": 16, "background": 16}


def zenoh_config(mode: str | None = DEFAULT_MODE, connect: Iterable[str] = (),
                 listen: Iterable[str] = (), config_file: str | None = None,
                 multicast: bool = False, gossip: bool = False) -> zenoh.Config:
    """A zenoh.Config: the file (if any), then mode/endpoints, then scouting.

    Scouting is always written, so a config file cannot turn multicast or
    gossip on behind the caller's back; empty endpoint lists leave the file's
    (or zenoh's default) endpoints alone.
    """
    conf = zenoh.Config.from_file(config_file) if config_file else zenoh.Config()
    if mode is not None:
        if mode not in MODES:
            raise ValueError(f"mode {mode!r} not in {MODES}")
        conf.insert_json5("mode", json.dumps(mode))
    if connect := list(connect):
        conf.insert_json5("connect/endpoints", json.dumps(connect))
    if listen := list(listen):
        conf.insert_json5("listen/endpoints", json.dumps(listen))
    conf.insert_json5("scouting/multicast/enabled", json.dumps(bool(multicast)))
    conf.insert_json5("scouting/gossip/enabled", json.dumps(bool(gossip)))
    if not config_file:
        # zenoh's default send queue holds 2 batches per priority: an allocator
        # putting one command per robot back to back lost the 3rd and later ones
        # under CPU load (congestion control "drop"), and a robot whose watchdog
        # then fires stops. 16 batches held every command in the fault tests.
        conf.insert_json5("transport/link/tx/queue/size", json.dumps(TX_QUEUE_SIZE))
    return conf


def config_from_args(args: argparse.Namespace) -> zenoh.Config:
    return zenoh_config(args.zenoh_mode, args.connect, args.listen, args.zenoh_config,
                        multicast=args.multicast_scouting, gossip=args.gossip_scouting)


def free_tcp_port() -> int:
    """A currently free loopback TCP port (for tests; racy by nature, but fine)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def loopback_endpoint(port: int | None = None) -> str:
    return f"tcp/127.0.0.1:{free_tcp_port() if port is None else port}"


def open_router(listen: str | Iterable[str], connect: Iterable[str] = (),
                gossip: bool = False) -> zenoh.Session:
    """A zenoh session in router mode: with no zenohd binary, this IS the router.

    Close it (or use it in a `with` block) like any session.
    """
    listen = [listen] if isinstance(listen, str) else list(listen)
    return zenoh.open(zenoh_config("router", connect, listen, gossip=gossip))


_CONGESTION = {"drop": zenoh.CongestionControl.DROP, "block": zenoh.CongestionControl.BLOCK}


def put_options(topic: str, lockstep: bool) -> dict:
    """kwargs for Session.put / Session.declare_publisher for a wire topic (wire.QOS)."""
    q = QOS["lockstep" if lockstep else "realtime"][topic]
    return dict(congestion_control=_CONGESTION[q.congestion],
                priority=getattr(zenoh.Priority, q.priority.upper()),
                express=q.express, encoding=zenoh.Encoding(ENCODING))
