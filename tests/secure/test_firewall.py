"""The per-source limit on the router's port (mrta.secure.firewall): what docs/deploy.md shows, what it guards.

That it keeps a restarted robot's session opening under churn: tests/system/test_churn.py (namespaces, root).
"""

from __future__ import annotations

import json
import re
from pathlib import Path

from mrta.secure.firewall import BURST, PER_HOST, RATE, iptables_rules, render
from mrta.wire.session import TLS_HANDSHAKE_TIMEOUT_MS, router_endpoint, zenoh_config

DOC = Path(__file__).resolve().parents[2] / "docs" / "deploy.md"


def test_the_rules_in_deploy_md_are_the_modules():
    text = DOC.read_text(encoding="utf-8")
    block = re.search(r"<!-- firewall-rules: (\d+) -->\n```\n(.*?)```", text, re.S)
    assert block, "docs/deploy.md has no firewall-rules block"
    assert block.group(2).strip() == render(int(block.group(1)))


def test_only_new_connections_to_the_port_from_other_hosts_are_limited_per_source():
    rules = iptables_rules(12345)
    jump = rules[-1]
    assert jump[:2] == ["-A", "INPUT"] and ["--dport", "12345"] == jump[4:6] and "--syn" in jump
    assert jump[jump.index("-i") - 1 : jump.index("-i") + 2] == ["!", "-i", "lo"]
    limit = next(r for r in rules if "hashlimit" in r)
    assert limit[limit.index("--hashlimit-mode") + 1] == "srcip"
    assert limit[limit.index("--hashlimit-above") + 1] == f"{RATE}/second" and limit[-1] == "DROP"
    held = next(r for r in rules if "connlimit" in r)
    assert held[held.index("--connlimit-above") + 1] == str(PER_HOST)
    assert RATE * 0.1 <= 0.25 and BURST * 0.1 <= 1.0  # zenoh's 100 ms a failure: the loop stays mostly free


def test_a_router_listens_with_the_tls_handshake_timeout_and_keeps_a_given_one():
    assert (
        router_endpoint("tls/0.0.0.0:7447") == f"tls/0.0.0.0:7447#tls_handshake_timeout_ms={TLS_HANDSHAKE_TIMEOUT_MS}"
    )
    assert (
        router_endpoint("tls/0.0.0.0:7447#tls_handshake_timeout_ms=500")
        == "tls/0.0.0.0:7447#tls_handshake_timeout_ms=500"
    )
    assert router_endpoint("tls/h:1#iface=eth0").endswith(";tls_handshake_timeout_ms=3000")
    assert router_endpoint("tcp/127.0.0.1:7447") == "tcp/127.0.0.1:7447"
    conf = zenoh_config("router", listen=["tls/127.0.0.1:7447"])
    assert json.loads(conf.get_json("listen/endpoints")) == [router_endpoint("tls/127.0.0.1:7447")]
    assert json.loads(conf.get_json("transport/unicast/accept_timeout")) == 5000
    client = zenoh_config("client", connect=["tls/127.0.0.1:7447"])
    assert json.loads(client.get_json("connect/endpoints")) == ["tls/127.0.0.1:7447"]
