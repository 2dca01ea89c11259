"""mrta secure: the team directory, the refusals of the TLS router and the ACL over real zenoh sessions.

Every session here is a real zenoh session on loopback (multicast and gossip off)
against a router opened with the team's router.json5. "Refused" means
zenoh.open fails: a client opens only once its link to the router is up. The
ACL tests observe with a read-only `monitor` identity; a forbidden put never
arrives, and each attacker's link also carries a permitted message after the
forbidden ones where its role has one (a link is FIFO, so that one arriving
means the forbidden ones were dealt with).
"""

from __future__ import annotations

import json
import queue
import shutil
import stat
import time

import pytest
import zenoh
from cryptography import x509
from cryptography.x509.oid import ExtensionOID

from mrta.config import load_scenario
from mrta.secure import pki
from mrta.secure.acl import access_control, grants
from mrta.secure.layout import SecureError, init, load_manifest, revoke
from mrta.wire import Command, Keys, RobotState, encode
from mrta.wire.session import router_endpoint, zenoh_config

from .conftest import identity_session, tls_endpoint, tls_router

# s a test waits for a message before it fails: a hang guard (ms on a quiet machine, seconds at load 14 on
# 2 cores or while a restarted router is reconnected to), never a speed bound. A message that must arrive is
# resent until it does: a declaration may not have reached the router yet.
HANG_GUARD = 30.0
pytestmark = pytest.mark.timeout(4 * HANG_GUARD)


def resend_until(put, got: queue.Queue, timeout: float = HANG_GUARD):
    """put() every 0.2 s until `got` yields an item; returns it (fails after the hang guard)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        put()
        try:
            return got.get(timeout=0.2)
        except queue.Empty:
            pass
    pytest.fail(f"nothing delivered within {timeout} s")


KEYS = Keys("default")
ROBOTS = load_scenario("exp1").robot_ids


def _json5(path):
    return json.loads("".join(line for line in path.read_text().splitlines(True) if not line.startswith("//")))


# --- the directory ----------------------------------------------------------------------------


def test_init_writes_a_ca_and_one_identity_per_process_with_secret_files_0600(team, tmp_path):
    m = load_manifest(team)
    assert set(m["identities"]) == {"allocator", "learner", "viewer", "monitor", *ROBOTS}
    assert m["identities"]["r1"] == "robot" and m["identities"]["monitor"] == "viewer"
    root = x509.load_pem_x509_certificate((team / "ca.pem").read_bytes())
    for name in ["router", *m["identities"]]:
        leaf, issuer = x509.load_pem_x509_certificates((team / "certs" / f"{name}.pem").read_bytes())
        assert pki.common_name(leaf.public_bytes(pki.serialization.Encoding.PEM)) == name
        leaf.verify_directly_issued_by(issuer)
        issuer.verify_directly_issued_by(root)
        conf = team / f"{name}.json5"
        assert stat.S_IMODE(conf.stat().st_mode) == 0o600, name  # it holds the private key
        tls = _json5(conf)["transport"]["link"]["tls"]
        assert tls["enable_mtls"] is True
        zenoh.Config.from_file(str(conf))  # zenoh reads it
    assert stat.S_IMODE((team / "ca.key").stat().st_mode) == 0o600
    assert stat.S_IMODE(team.stat().st_mode) == 0o700
    assert _json5(team / "r1.json5")["connect"]["endpoints"] == ["tls/127.0.0.1:7447"]
    assert _json5(team / "router.json5")["listen"]["endpoints"] == [router_endpoint("tls/127.0.0.1:7447")]
    # remote router hosts: in the router's certificate, the first one dialled, all interfaces listened on
    d = tmp_path / "lan"
    init(d, load_scenario("exp1"), router_hosts=["10.0.0.1", "alloc-host"], extras=["standby=allocator"])
    leaf = x509.load_pem_x509_certificates((d / "certs" / "router.pem").read_bytes())[0]
    san = leaf.extensions.get_extension_for_oid(ExtensionOID.SUBJECT_ALTERNATIVE_NAME).value
    assert {"localhost", "alloc-host"} <= set(san.get_values_for_type(x509.DNSName))
    assert {"127.0.0.1", "10.0.0.1"} <= {str(a) for a in san.get_values_for_type(x509.IPAddress)}
    assert _json5(d / "r3.json5")["connect"]["endpoints"] == ["tls/10.0.0.1:7447"]
    assert _json5(d / "router.json5")["listen"]["endpoints"] == [router_endpoint("tls/0.0.0.0:7447")]
    assert load_manifest(d)["identities"]["standby"] == "allocator"


def test_init_refuses_an_existing_team_and_bad_names(team, tmp_path):
    sc = load_scenario("exp1")
    with pytest.raises(SecureError, match="already holds a team"):
        init(team, sc)
    for extras, why in ((["r1"], "taken"), (["a/b"], "characters"), (["x=robot"], "role"), (["router"], "taken")):
        with pytest.raises(SecureError, match=why):
            init(tmp_path / "bad", sc, extras=extras)
        assert not (tmp_path / "bad" / "identities.json").exists()
    with pytest.raises(SecureError, match="cannot be revoked"):
        revoke(team, "router")
    with pytest.raises(SecureError, match="no identity 'r9'"):
        revoke(team, "r9")


def test_the_acl_is_deny_by_default_and_each_role_puts_only_its_keys():
    acl = access_control(
        KEYS, {"allocator": "allocator", "learner": "learner", "viewer": "viewer", **{r: "robot" for r in ROBOTS}}
    )
    assert acl["enabled"] is True and acl["default_permission"] == "deny"
    rules = {r["id"]: r for r in acl["rules"]}
    subjects = {s["id"]: s for s in acl["subjects"]}

    def puts(name):
        return {
            k
            for rid in next(p for p in acl["policies"] if p["id"] == name)["rules"]
            for k in rules[rid]["key_exprs"]
            if "put" in rules[rid]["messages"] and rules[rid]["flows"] == ["ingress"]
        }

    assert puts("r1") == {KEYS.state("r1"), KEYS.near_own("r1"), KEYS.info("r1"), KEYS.heartbeat("r1")}  # its own
    assert puts("learner") == {KEYS.all_psi, KEYS.heartbeat("learner")}
    assert {KEYS.all_cmds, KEYS.allocation, KEYS.specialization, KEYS.heartbeat("allocator")} <= puts("allocator")
    assert "tick" not in str(puts("allocator"))  # protocol v2 has no lock-step tick key
    assert "viewer" in subjects and puts("viewer") == set()  # it reads, it never writes
    assert subjects["r2"] == {"id": "r2", "cert_common_names": ["r2"]}
    # not another robot's commands; every state (its own safety filter's neighbours, protocol v2), and the cells
    assert grants(KEYS, "robot", "r2").read == (KEYS.cmd("r2"), KEYS.all_states, KEYS.all_near)
    assert grants(KEYS, "robot", "r1").token == (KEYS.alive_any("agent", "r1"),)


# --- refusals -----------------------------------------------------------------------------------


def _refused(conf: zenoh.Config) -> bool:
    try:
        zenoh.open(conf).close()
    except zenoh.ZError:
        return True
    return False


def _tls_conf(ep: str, **tls) -> zenoh.Config:
    conf = zenoh_config("client", [ep])
    for k, v in tls.items():
        conf.insert_json5(f"transport/link/tls/{k}", json.dumps(v))
    return conf


def test_the_tls_router_refuses_plain_tcp_no_ca_no_certificate_another_ca_and_a_revoked_identity(
    team, other_team, tmp_path
):
    own = _json5(team / "r1.json5")["transport"]["link"]["tls"]
    with tls_router(team) as ep:
        identity_session(team / "r1.json5", ep).close()  # the control: a good identity gets in
        port = ep.rsplit(":", 1)[1]
        assert _refused(zenoh_config("client", [f"tcp/127.0.0.1:{port}"]))  # plain TCP to the TLS port
        assert _refused(_tls_conf(ep))  # TLS without the CA: the router's certificate is not trusted
        assert _refused(_tls_conf(ep, root_ca_certificate_base64=own["root_ca_certificate_base64"]))  # no cert
        assert _refused(zenoh_config(None, [ep], (), str(other_team / "r1.json5")))  # another CA's identity
        # another CA's certificate, but trusting this team's CA: the router refuses it (mutual TLS)
        theirs = _json5(other_team / "r1.json5")["transport"]["link"]["tls"]
        assert _refused(
            _tls_conf(
                ep,
                root_ca_certificate_base64=own["root_ca_certificate_base64"],
                connect_certificate_base64=theirs["connect_certificate_base64"],
                connect_private_key_base64=theirs["connect_private_key_base64"],
                enable_mtls=True,
            )
        )
    d = tmp_path / "team"
    shutil.copytree(team, d)
    stolen = tmp_path / "r2-stolen.json5"
    shutil.copy(d / "r2.json5", stolen)  # what a thief holds
    revoke(d, "r2")
    assert not (d / "r2.json5").exists() and (d / "revoked" / "r2.json5").exists()
    assert "r2" not in {s["id"] for s in _json5(d / "router.json5")["access_control"]["subjects"]}
    with tls_router(d) as ep:  # the router restarted with the regenerated router.json5
        assert _refused(zenoh_config(None, [ep], (), str(stolen)))
        identity_session(d / "r1.json5", ep).close()  # the others still get in


# --- the ACL --------------------------------------------------------------------------------------


class Monitor:
    """A read-only identity subscribed to the whole team: every put and liveliness token that arrives."""

    def __init__(self, session):
        self.q = queue.Queue()
        session.declare_subscriber(KEYS.everything, lambda s: self.q.put((str(s.key_expr), s.payload.to_bytes())))
        session.liveliness().declare_subscriber(
            KEYS.all_alive(), lambda s: self.q.put((str(s.key_expr), b"token")), history=True
        )
        self.seen: list = []

    def wait_for(self, key: str, payload: bytes, resend=lambda: None, timeout: float = HANG_GUARD) -> list:
        """Until (key, payload) was seen, calling resend() every 0.2 s (a put that may precede the routes)."""
        deadline = time.monotonic() + timeout
        while (key, payload) not in self.seen:
            assert time.monotonic() < deadline, f"no {key} within {timeout} s"
            resend()
            try:
                while True:
                    self.seen.append(self.q.get(timeout=0.2))
                    if (key, payload) in self.seen:
                        break
            except queue.Empty:
                pass
        return self.seen

    def settle(self, quiet: float = 0.5) -> list:
        try:
            while True:
                self.seen.append(self.q.get(timeout=quiet))
        except queue.Empty:
            return self.seen


def _state(robot: str, x: float = 0.0) -> bytes:
    return encode(RobotState(robot, 0, 0, 0.0, "unicycle", (x, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0)))


def test_the_viewer_cannot_put_on_any_key_and_r2_cannot_put_on_r1s_keys(team):
    forbidden = {
        "viewer": [
            KEYS.cmd("r1"),
            KEYS.state("r1"),
            KEYS.psi("r1"),
            KEYS.allocation,
            KEYS.specialization,
            KEYS.heartbeat("viewer"),
            KEYS.heartbeat("allocator"),
        ],
        "r2": [KEYS.state("r1"), KEYS.heartbeat("r1"), KEYS.cmd("r1"), KEYS.psi("r1"), KEYS.allocation],
    }
    attack = encode(Command("r1", 0, (0.2, 0.2), "f4ke", 10**9, 10**9, 0.0))
    with tls_router(team) as ep:
        sessions = {n: identity_session(team / f"{n}.json5", ep) for n in ("monitor", "viewer", "r1", "r2")}
        try:
            mon = Monitor(sessions["monitor"])
            r1_cmds = queue.Queue()
            sessions["r1"].declare_subscriber(KEYS.cmd("r1"), lambda s: r1_cmds.put(s.payload.to_bytes()))
            # the declarations reached the router: r1's own state (a permitted put) comes through
            mon.wait_for(
                KEYS.state("r1"), _state("r1", 0.125), lambda: sessions["r1"].put(KEYS.state("r1"), _state("r1", 0.125))
            )
            for who, keys in forbidden.items():
                for key in keys:
                    sessions[who].put(key, attack)
            tokens = [
                sessions["viewer"].liveliness().declare_token(KEYS.alive("agent", "r1", "i1")),
                sessions["viewer"].liveliness().declare_token(KEYS.alive("allocator", "allocator", "i1")),
                sessions["r2"].liveliness().declare_token(KEYS.alive("agent", "r1", "i1")),
            ]
            # the permitted controls, on the attackers' own links where they have one
            tokens.append(sessions["r2"].liveliness().declare_token(KEYS.alive("agent", "r2", "i1")))
            mon.wait_for(
                KEYS.state("r2"), _state("r2", 0.5), lambda: sessions["r2"].put(KEYS.state("r2"), _state("r2", 0.5))
            )
            mon.wait_for(KEYS.alive("agent", "r2", "i1"), b"token")
            mon.wait_for(
                KEYS.state("r1"), _state("r1", 0.25), lambda: sessions["r1"].put(KEYS.state("r1"), _state("r1", 0.25))
            )
            seen = mon.settle()
            leaked = [(k, p) for k, p in seen if p == attack]
            assert leaked == [], leaked
            got_tokens = {k for k, p in seen if p == b"token"}
            assert got_tokens == {KEYS.alive("agent", "r2", "i1")}  # r2's own; none of the forged ones
            assert r1_cmds.empty()  # r1 got no command from the viewer or from r2
            del tokens
        finally:
            for s in sessions.values():
                s.close()


def test_a_robot_puts_a_state_only_on_its_own_cell_keys(team):
    # r2 on r1's cell keys (the cell r1 is in, and another): refused by the router; r2 on its own: delivered.
    # The near-key subscriber is a robot (r1), as a guard is: it may read every cell.
    with tls_router(team) as ep:
        sessions = {n: identity_session(team / f"{n}.json5", ep) for n in ("monitor", "r1", "r2")}
        try:
            mon, near = Monitor(sessions["monitor"]), queue.Queue()
            sessions["r1"].declare_subscriber(
                KEYS.all_near, lambda s: near.put((str(s.key_expr), s.payload.to_bytes()))
            )
            forged = [
                (KEYS.near("r1", (0, 0)), _state("r1", 0.125)),
                (KEYS.near("r1", (3, -2)), _state("r2", 0.8)),
                (KEYS.near("r1", (0, 0)), _state("r2", 0.1)),
            ]
            mon.wait_for(
                KEYS.near("r2", (0, 0)),
                _state("r2", 0.1),
                lambda: sessions["r2"].put(KEYS.near("r2", (0, 0)), _state("r2", 0.1)),
            )
            for key, payload in forged:
                sessions["r2"].put(key, payload)
            own = (KEYS.near("r2", (2, 0)), _state("r2", 0.5))  # the control, after them on the same link
            mon.wait_for(*own, lambda: sessions["r2"].put(*own))
            got = resend_until(lambda: sessions["r2"].put(*own), near)
            while got != own:
                got = near.get(timeout=HANG_GUARD)
            seen = mon.settle() + list(near.queue)
            assert [kp for kp in seen if kp in forged] == []
        finally:
            for s in sessions.values():
                s.close()


def test_each_identity_reads_only_what_its_role_reads(team):
    # a subscription beyond the role's keys (another robot's commands, the whole team) is refused whole
    with tls_router(team) as ep:
        sessions = {n: identity_session(team / f"{n}.json5", ep) for n in ("allocator", "r1", "r2", "viewer")}
        try:
            subs = {
                ("r2", "own"): KEYS.cmd("r2"),
                ("r2", "r1"): KEYS.cmd("r1"),
                ("r2", "all"): KEYS.everything,
                ("r1", "own"): KEYS.cmd("r1"),
                ("viewer", "all"): KEYS.everything,
            }
            got = {w: queue.Queue() for w in subs}
            for (n, what), key in subs.items():
                sessions[n].declare_subscriber(key, lambda smp, w=(n, what): got[w].put(str(smp.key_expr)))

            def put_both():  # resent until every permitted subscriber has both: the routes may lag
                sessions["allocator"].put(KEYS.cmd("r1"), encode(Command("r1", 0, (0.0, 0.0), "a11ce", 1, 0, 0.0)))
                sessions["allocator"].put(KEYS.cmd("r2"), encode(Command("r2", 0, (0.0, 0.0), "a11ce", 2, 0, 0.0)))

            assert resend_until(put_both, got[("r2", "own")]) == KEYS.cmd("r2")  # the control: its own command
            assert resend_until(put_both, got[("r1", "own")]) == KEYS.cmd("r1")
            viewer = {resend_until(put_both, got[("viewer", "all")])}
            while viewer != {KEYS.cmd("r1"), KEYS.cmd("r2")}:
                viewer.add(resend_until(put_both, got[("viewer", "all")]))
                assert viewer <= {KEYS.cmd("r1"), KEYS.cmd("r2")}, viewer
            time.sleep(0.5)
            assert got[("r2", "r1")].empty()  # r2 never saw r1's command...
            assert set(got[("r2", "all")].queue) <= {KEYS.cmd("r2")}  # ...nor anything but its own
        finally:
            for s in sessions.values():
                s.close()


def test_identities_reconnect_by_themselves_after_a_router_restart(team):
    """The router restarted on the same endpoint (what `revoke` asks for): clients come back on their own."""
    from mrta.wire.session import open_router

    ep = tls_endpoint()
    got = queue.Queue()
    router = open_router(ep, config_file=str(team / "router.json5"))
    try:
        r1, alloc = (identity_session(team / f"{n}.json5", ep) for n in ("r1", "allocator"))
        alloc.declare_subscriber(KEYS.state("r1"), lambda s: got.put(time.monotonic()))
        resend_until(lambda: r1.put(KEYS.state("r1"), _state("r1")), got)
        router.close()
        down = time.monotonic()
        time.sleep(1.0)
        router = open_router(ep, config_file=str(team / "router.json5"))
        while not got.empty():
            got.get()
        # the clients reconnect (zenoh's backoff, seconds) and redeclare by themselves: no time bound, a hang guard
        back = resend_until(lambda: r1.put(KEYS.state("r1"), _state("r1")), got, timeout=2 * HANG_GUARD) - down
        print(f"router down for 1.0 s: states flow again {back:.2f} s after it went down")
        r1.close()
        alloc.close()
    finally:
        router.close()
