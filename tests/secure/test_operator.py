"""The operator role (docs/missions.md sec. 3): only an operator identity puts task operations, on its own key;
one added later gets in; a revoked one is refused. Real zenoh sessions against the team's TLS router."""

from __future__ import annotations

import queue
import shutil
import time

import pytest
import zenoh

from mrta.config import load_scenario
from mrta.secure.acl import access_control, grants
from mrta.secure.layout import SecureError, add, init, load_manifest, revoke
from mrta.wire import Keys, encode
from mrta.wire.tasks import TaskOp

from .conftest import identity_session, tls_router

KEYS = Keys("default")
HANG_GUARD = 30.0
pytestmark = pytest.mark.timeout(6 * HANG_GUARD)


def _op(operator: str, op_id: int) -> bytes:
    return encode(TaskOp(operator, op_id, "cancel", "t1", "", (), ()))


@pytest.fixture
def ops_team(tmp_path):
    d = tmp_path / "team"
    init(d, load_scenario("exp1"), extras=["monitor", "op1=operator"])
    return d


def test_the_acl_rows_of_the_task_keys():
    ids = {"allocator": "allocator", "learner": "learner", "viewer": "viewer", "op1": "operator", "r1": "robot"}
    acl = access_control(KEYS, ids)
    rules = {r["id"]: r for r in acl["rules"]}

    def keys_of(name, message, flow):
        pol = next(p for p in acl["policies"] if p["id"] == name)
        return {
            k
            for rid in pol["rules"]
            if message in rules[rid]["messages"] and rules[rid]["flows"] == [flow]
            for k in rules[rid]["key_exprs"]
        }

    assert keys_of("op1", "put", "ingress") == {KEYS.task_op("op1")}  # its own operations, nothing else
    assert keys_of("op1", "declare_subscriber", "ingress") == {KEYS.task_reply("op1"), KEYS.tasks}
    assert {KEYS.all_task_replies, KEYS.tasks} <= keys_of("allocator", "put", "ingress")
    assert KEYS.all_task_ops in keys_of("allocator", "declare_subscriber", "ingress")
    for name in ("r1", "learner", "viewer", "allocator"):  # nobody else may put an operation
        assert not any("task/op" in k for k in keys_of(name, "put", "ingress")), name
    assert grants(KEYS, "operator", "op1").token == ()


def test_secure_add_and_its_refusals(ops_team):
    m = add(ops_team, "op2", "operator")
    assert m["identities"]["op2"] == "operator" and (ops_team / "op2.json5").exists()
    assert load_manifest(ops_team)["identities"]["op2"] == "operator"
    for name, role, why in (
        ("op2", "operator", "taken"),
        ("r1", "operator", "taken"),
        ("a/b", "operator", "characters"),
        ("x", "robot", "kind"),  # a robot beyond the scenario needs its kind
        ("x", "pilot", "role"),
        ("router", "viewer", "taken"),
    ):
        with pytest.raises(SecureError, match=why):
            add(ops_team, name, role)
    with pytest.raises(SecureError, match="kind"):
        add(ops_team, "r9", "robot", "hovercraft")
    m = add(ops_team, "r9", "robot", "single_integrator")  # a robot beyond the scenario's list
    assert m["identities"]["r9"] == "robot" and m["kinds"] == {"r9": "single_integrator"}
    assert load_manifest(ops_team)["kinds"]["r9"] == "single_integrator" and (ops_team / "r9.json5").exists()


def test_only_an_operator_puts_operations_on_its_own_key_and_a_revoked_one_is_refused(ops_team):
    add(ops_team, "op2", "operator")  # added after init
    with tls_router(ops_team) as ep:
        s = {n: identity_session(ops_team / f"{n}.json5", ep) for n in ("monitor", "op1", "op2", "r1", "viewer")}
        try:
            got = queue.Queue()
            s["monitor"].declare_subscriber(
                f"{KEYS.root}/task/**", lambda x: got.put((str(x.key_expr), x.payload.to_bytes()))
            )
            forged = [("r1", "r1"), ("r1", "op1"), ("viewer", "viewer"), ("op1", "op2"), ("op2", "op1")]
            control = (KEYS.task_op("op1"), _op("op1", 1))
            deadline = time.monotonic() + HANG_GUARD
            while got.empty():  # the routes up: op1's own operation arrives
                assert time.monotonic() < deadline
                s["op1"].put(*control)
                time.sleep(0.2)
            for who, key_owner in forged:
                s[who].put(KEYS.task_op(key_owner), _op(key_owner, 2))
            for who in ("op1", "op2"):  # the controls, after the forgeries on the same links
                s[who].put(KEYS.task_op(who), _op(who, 3))
            seen = set()
            while not {(KEYS.task_op("op1"), _op("op1", 3)), (KEYS.task_op("op2"), _op("op2", 3))} <= seen:
                seen.add(got.get(timeout=HANG_GUARD))
            time.sleep(0.5)
            seen |= set(got.queue)
            assert all(payload != _op(owner, 2) for owner in ("r1", "op1", "op2", "viewer") for _, payload in seen)
        finally:
            for x in s.values():
                x.close()
    revoke(ops_team, "op1")
    shutil.copy(ops_team / "revoked" / "op1.json5", ops_team / "op1-kept.json5")
    with tls_router(ops_team) as ep:
        with pytest.raises(zenoh.ZError):
            identity_session(ops_team / "op1-kept.json5", ep).close()
        identity_session(ops_team / "op2.json5", ep).close()  # the control: the other operator gets in


def test_a_robot_added_beyond_the_scenario_gets_its_own_robot_rows_and_nothing_else(ops_team):
    """`mrta secure add DIR --robot r9 --kind K` (docs/missions.md sec. 4): the router's ACL gives r9 exactly a robot's
    rows on its own keys (an identity for joining an open team), and r1's rows do not reach r9's keys."""
    m = add(ops_team, "r9", "robot", "unicycle")
    acl = access_control(KEYS, m["identities"])
    rules = {r["id"]: r for r in acl["rules"]}

    def puts(name):
        pol = next(p for p in acl["policies"] if p["id"] == name)
        return {
            k
            for rid in pol["rules"]
            if "put" in rules[rid]["messages"] and rules[rid]["flows"] == ["ingress"]
            for k in rules[rid]["key_exprs"]
        }

    assert puts("r9") == {KEYS.state("r9"), KEYS.near_own("r9"), KEYS.info("r9"), KEYS.heartbeat("r9")}
    assert not any("/r9/" in k or k.endswith("/r9") for k in puts("r1"))
    assert grants(KEYS, "robot", "r9").token == (KEYS.alive_any("agent", "r9"),)
