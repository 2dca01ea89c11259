"""The packet filter that keeps the router's TLS port open under connection churn (docs/deploy.md sec. 8).

zenoh's TLS accept loop sleeps 100 ms after every failed handshake (zenoh issue 2685): ten
connect-and-close a second from anywhere hold back every new session, and what queued meanwhile
in the kernel's accept queue (up to 1024 connections) drains at 10 a second after the churn stops.
No zenoh setting changes that; a per-source limit in front of the port does: each source host may
open RATE new connections a second (BURST at once: a host's processes reconnecting together after a
router restart) and hold PER_HOST at a time (a held connection costs the loop its 100 ms when it
ends). Loopback is left alone: the launcher's own children connect there.
"""

from __future__ import annotations

RATE = 2  # new connections a second from one source address: 0.2 s a second of the accept loop at most
BURST = 6
PER_HOST = 16  # connections open at once from one address: a host running more mrta processes needs more


def chain(port: int) -> str:
    return f"mrta-{port}"


def iptables_rules(port: int, rate: int = RATE, burst: int = BURST, per_host: int = PER_HOST) -> list[list[str]]:
    """The iptables arguments (one command each, without the `iptables` itself) that guard `port`."""
    c = chain(port)
    return [
        ["-N", c],
        ["-A", c, "-p", "tcp", "-m", "connlimit", "--connlimit-above", str(per_host), "--connlimit-mask", "32"]
        + ["-j", "REJECT", "--reject-with", "tcp-reset"],
        ["-A", c, "-m", "hashlimit", "--hashlimit-name", c, "--hashlimit-mode", "srcip"]
        + ["--hashlimit-above", f"{rate}/second", "--hashlimit-burst", str(burst), "-j", "DROP"],
        ["-A", "INPUT", "-p", "tcp", "--dport", str(port), "--syn", "!", "-i", "lo", "-j", c],
    ]


def render(port: int) -> str:
    """The rules as shell commands (what docs/deploy.md shows for the default port)."""
    return "\n".join(" ".join(["iptables", *r]) for r in iptables_rules(port))
