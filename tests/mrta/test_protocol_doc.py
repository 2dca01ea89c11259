"""docs/protocol.md states the numbers the code uses: the session settings table row by row, the lease everywhere.

A client written from the page alone must configure its sessions as mrta's are; so every row of the page's
session-settings table is parsed and compared with the value mrta.wire.session writes into a real zenoh config,
and every key the code sets must have a row. Changing either side without the other fails here.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest

from mrta.agents import phase
from mrta.agents.node import loop as agent_loop
from mrta.agents.node import process as agent_process
from mrta.learner.node import process as learner_process
from mrta.wire import process
from mrta.wire import session as zs

ROOT = Path(__file__).resolve().parents[2]
PROTOCOL = (ROOT / "docs" / "protocol.md").read_text(encoding="utf-8")
DOCS = {p.name: p.read_text(encoding="utf-8") for p in [*(ROOT / "docs").glob("*.md"), ROOT / "README.md"]}
LEASE_S = zs.TRANSPORT["transport/link/tx/lease"] / 1000  # ms -> s


def settings_table() -> dict[str, tuple[object, str, str]]:
    """key -> (value, unit, meaning) of the rows after the session-settings marker."""
    start = PROTOCOL.index("<!-- session-settings")
    rows = {}
    for line in PROTOCOL[start:].splitlines()[1:]:
        if not line.startswith("|"):
            if rows:
                break
            continue
        cells = [c.strip() for c in line.strip("|").split("|")]
        if cells[0] in ("zenoh key", "") or set(cells[0]) <= {"-"}:
            continue
        key = re.match(r"`([^`]+)`", cells[0]).group(1)
        rows[key] = (json.loads(cells[1].strip("`")), cells[2], cells[4])
    return rows


def code_settings() -> dict[str, object]:
    """Every key mrta writes, with its value, read back from the configs zenoh_config builds."""
    client = zs.zenoh_config("client")
    router = zs.zenoh_config("router", listen=["tls/127.0.0.1:7447"])
    out = {key: json.loads(client.get_json(key)) for key in zs.required_settings()}
    out.update({key: json.loads(router.get_json(key)) for key in zs.ROUTER_TRANSPORT})
    (endpoint,) = zs.listen_endpoints(router)
    out["tls_handshake_timeout_ms"] = int(re.search(r"tls_handshake_timeout_ms=(\d+)", endpoint).group(1))
    return out


def test_every_session_setting_the_code_writes_is_in_the_table_with_its_value():
    table, code = settings_table(), code_settings()
    assert set(table) == set(code), (
        f"only in the doc: {set(table) - set(code)}; only in the code: {set(code) - set(table)}"
    )
    for key, value in code.items():
        assert table[key][0] == value, f"docs/protocol.md says {key} = {table[key][0]!r}, the code writes {value!r}"


def test_the_table_gives_each_number_its_unit_and_the_periods_it_implies():
    table = settings_table()
    for key, (value, unit, _) in table.items():
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            assert unit not in ("", "-"), f"{key}: no unit"
    lease_ms = table["transport/link/tx/lease"][0]
    assert table["transport/link/tx/lease"][1] == "ms"
    assert f"({LEASE_S:g} s)" in table["transport/link/tx/lease"][2]
    per_lease = table["transport/link/tx/keep_alive"][0]
    assert "divisor" in table["transport/link/tx/keep_alive"][1]
    assert f"= {lease_ms / per_lease:g} ms" in table["transport/link/tx/keep_alive"][2]
    wait = table["transport/link/tx/queue/congestion_control/block/wait_before_close"]
    assert wait[1] == "us" and f"({wait[0] / 1e6:g} s)" in wait[2]


@pytest.mark.parametrize("name", sorted(DOCS))
def test_every_lease_figure_in_the_docs_is_the_sessions_lease(name):
    text = re.sub(r"\s+", " ", DOCS[name])
    figures = re.findall(r"(\d+(?:\.\d+)?) s lease", text) + re.findall(r"lease \((\d+(?:\.\d+)?) s\)", text)
    figures += re.findall(r"lease(?: of| is)? (\d+(?:\.\d+)?) s\b", text)
    assert all(float(f) == LEASE_S for f in figures), f"{name} states a lease of {figures} s; the code's is {LEASE_S:g}"


def test_the_stated_robot_timings_are_the_codes():
    text = re.sub(r"\s+", " ", PROTOCOL)
    assert f"an agent and the allocator put one every {process.HEARTBEAT_PERIOD:g} s" in text
    assert f"the learner every {learner_process.HEARTBEAT_PERIOD:g} s" in text
    assert f"then every {agent_process.INFO_PERIOD:g} s" in text
    assert f"re-published every {agent_loop.REPUBLISH:g} s" in text
    assert agent_loop.SEQ_START == 2**32 and "from 0 .. 2^32 - 1" in text
    assert f"With L = {phase.PHASE_LEAD * 1000:g} ms" in text
    assert (
        f"shift = clamp({phase.PHASE_GAIN:g} e, -{phase.PHASE_MAX_SHIFT:g} dt, +{phase.PHASE_MAX_SHIFT:g} dt)" in text
    )
