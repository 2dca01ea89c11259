"""`mrta secure init` and `revoke`: the files of a secured team in one directory.

    DIR/identities.json   team, scenario, router hosts and port, name -> role, the revoked names
    DIR/ca.pem            the root CA certificate (public)
    DIR/ca.key            its key (0600): only needed to add identities; keep DIR/ offline after init
    DIR/certs/<name>.pem  each identity's certificate chain (public)
    DIR/router.json5      the router: TLS listen endpoints, its key, the trust bundle, the ACL (0600)
    DIR/<name>.json5      every other identity: connect endpoint, the CA, its certificate and key (0600)
    DIR/revoked/<name>.json5   a revoked identity's file, kept for the record

Each <name>.json5 is self-contained (certificates and key inline): the one file a remote host needs
(`--config` it, or `--secure DIR --name NAME`). Revoking a name removes its issuer from the router's trust
bundle (its handshake is refused) AND its subject from the ACL; zenoh's TLS config has no CRL and reads
both at start, so the router must be restarted to apply it.
"""

from __future__ import annotations

import base64
import json
import os
from pathlib import Path

from cryptography import x509
from cryptography.hazmat.primitives import serialization

from mrta.secure import pki
from mrta.secure.acl import ROLES, access_control
from mrta.validate import ID_RE
from mrta.wire import Keys
from mrta.wire.session import ROUTER_TRANSPORT, router_endpoint

MANIFEST = "identities.json"
DEFAULT_PORT = 7447
LOOPBACK_HOSTS = ("localhost", "127.0.0.1", "::1")
RESERVED = ("router", "ca", "identities", "certs", "revoked")


class SecureError(ValueError):
    """A request `mrta secure` cannot carry out (a bad name, an existing team, an unknown identity)."""


def _b64(data: bytes) -> str:
    return base64.b64encode(data).decode("ascii")


def _write(path: Path, data: bytes | str, secret: bool = False) -> None:
    """Write a file; a secret is created 0600 (never readable by others, even for an instant)."""
    data = data.encode() if isinstance(data, str) else data
    path.parent.mkdir(parents=True, exist_ok=True)
    if secret:
        if path.exists():
            path.unlink()
        fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
    else:
        path.write_bytes(data)


def _json5(header: str, conf: dict) -> str:
    """A zenoh JSON5 file: comment lines, then the config (JSON is JSON5)."""
    return "".join(f"// {line}\n" for line in header.splitlines()) + json.dumps(conf, indent=2) + "\n"


def parse_extras(extras) -> dict[str, str]:
    """--extra NAME (a read-only viewer) or NAME=ROLE (ROLE one of acl.ROLES but robot)."""
    out = {}
    for item in extras:
        name, _, role = item.partition("=")
        role = role or "viewer"
        if role not in ROLES or role == "robot":
            raise SecureError(f"--extra {item}: role {role!r} not one of {[r for r in ROLES if r != 'robot']}")
        out[name] = role
    return out


def identities_of(robot_ids, extras: dict[str, str]) -> dict[str, str]:
    """name -> role: allocator, learner, every robot, the viewer, the extras (names checked, no duplicates)."""
    ids = {"allocator": "allocator", "learner": "learner", "viewer": "viewer"}
    for rid in robot_ids:
        if rid in ids:
            raise SecureError(f"robot id {rid!r} clashes with the {ids[rid]} identity")
        ids[rid] = "robot"
    for name, role in extras.items():
        if not ID_RE.fullmatch(name):
            raise SecureError(f"--extra {name!r}: a name is 1-64 characters from [A-Za-z0-9_-]")
        if name in ids or name in RESERVED:
            raise SecureError(f"--extra {name!r}: the name is taken")
        ids[name] = role
    return ids


def _tls(**files: bytes) -> dict:
    return {f"{k}_base64": _b64(v) for k, v in files.items()}


def router_config(manifest: dict, router: pki.Issued, trust: bytes) -> dict:
    keys = Keys(manifest["team"])
    acting = {n: r for n, r in manifest["identities"].items() if n not in manifest["revoked"]}
    return {
        "mode": "router",
        "listen": {"endpoints": [router_endpoint(e) for e in manifest["listen"]]},
        "transport": {
            "unicast": {"accept_timeout": ROUTER_TRANSPORT["transport/unicast/accept_timeout"]},
            "link": {
                "protocols": ["tls"],  # no plaintext link, whatever endpoint is added
                "tls": {
                    **_tls(
                        listen_certificate=router.chain_pem,
                        listen_private_key=router.key_pem,
                        root_ca_certificate=trust,
                    ),
                    "enable_mtls": True,
                },
            },
        },
        "access_control": access_control(keys, acting),
    }


def identity_config(manifest: dict, ident: pki.Issued, ca_pem: bytes) -> dict:
    host = manifest["router_hosts"][0]
    host = f"[{host}]" if ":" in host else host
    return {
        "mode": "client",
        "connect": {"endpoints": [f"tls/{host}:{manifest['port']}"]},
        "transport": {
            "link": {
                "protocols": ["tls"],
                "tls": {
                    **_tls(
                        root_ca_certificate=ca_pem,
                        connect_certificate=ident.chain_pem,
                        connect_private_key=ident.key_pem,
                    ),
                    "enable_mtls": True,
                    "verify_name_on_connect": True,
                },
            }
        },
    }


def load_manifest(d: Path) -> dict:
    path = Path(d) / MANIFEST
    try:
        return json.loads(path.read_text())
    except FileNotFoundError:
        raise SecureError(f"{d}: not a team directory (no {MANIFEST}; `mrta secure init {d} --scenario ...`)") from None
    except (OSError, json.JSONDecodeError) as exc:
        raise SecureError(f"{path}: unreadable: {exc}") from exc


def _router_json5(d: Path, manifest: dict) -> None:
    """(Re)write router.json5 from the manifest and the certificates on disk (the trust bundle of the acting)."""
    trust = b"".join(
        x509.load_pem_x509_certificates((d / "certs" / f"{n}.pem").read_bytes())[1].public_bytes(
            serialization.Encoding.PEM
        )
        for n in sorted(manifest["identities"])
        if n not in manifest["revoked"]
    )
    router = pki.Issued("router", (d / "certs" / "router.pem").read_bytes(), b"", _read_router_key(d))
    header = (
        f"mrta secure: the router of team {manifest['team']!r} (scenario {manifest['scenario']}).\n"
        f"SECRET: holds the router's private key. Revoked: {', '.join(manifest['revoked']) or 'none'}.\n"
        "Regenerated by `mrta secure revoke`; restart the router after it."
    )
    _write(d / "router.json5", _json5(header, router_config(manifest, router, trust)), secret=True)


def _read_router_key(d: Path) -> bytes:
    conf = json.loads("".join(l for l in (d / "router.json5").read_text().splitlines(True) if not l.startswith("//")))
    return base64.b64decode(conf["transport"]["link"]["tls"]["listen_private_key_base64"])


def init(d: str | Path, scenario, router_hosts=(), extras=(), team: str = "default", port: int = DEFAULT_PORT) -> dict:
    """Create the team directory: CA, one identity per process of `scenario`, every zenoh config. Returns the manifest."""
    d = Path(d)
    if (d / MANIFEST).exists():
        raise SecureError(f"{d} already holds a team ({MANIFEST}); remove it or choose another directory")
    Keys(team)  # a bad team id fails here, before any file is written
    if not 0 < port < 65536:
        raise SecureError(f"--port {port}: not a TCP port")
    ids = identities_of(scenario.robot_ids, parse_extras(extras))
    hosts = list(dict.fromkeys(list(router_hosts) or ["127.0.0.1"]))
    remote = any(h not in LOOPBACK_HOSTS for h in hosts)
    manifest = {
        "version": 1,
        "team": team,
        "scenario": scenario.name,
        "port": port,
        "router_hosts": hosts,
        "listen": [f"tls/{'0.0.0.0' if remote else '127.0.0.1'}:{port}"],
        "identities": ids,
        "revoked": [],
    }
    d.mkdir(parents=True, exist_ok=True)
    os.chmod(d, 0o700)
    root, root_key = pki.new_root()
    ca_pem = pki.cert_pem(root)
    _write(d / "ca.pem", ca_pem)
    _write(d / "ca.key", pki.key_pem(root_key), secret=True)
    router = pki.issue("router", root, root_key, hosts=list(dict.fromkeys(list(LOOPBACK_HOSTS) + hosts)))
    _write(d / "certs" / "router.pem", router.chain_pem)
    trust = b""
    for name, role in ids.items():
        ident = pki.issue(name, root, root_key)
        trust += ident.issuer_pem
        _write(d / "certs" / f"{name}.pem", ident.chain_pem)
        header = (
            f"mrta secure: identity {name!r} ({role}) of team {team!r} (scenario {scenario.name}).\n"
            f"SECRET: holds its private key. Use: mrta <command> --config {name}.json5, "
            f"or --secure DIR --name {name}."
        )
        _write(d / f"{name}.json5", _json5(header, identity_config(manifest, ident, ca_pem)), secret=True)
    header = f"mrta secure: the router of team {team!r} (scenario {scenario.name}).\nSECRET: holds its private key."
    _write(d / "router.json5", _json5(header, router_config(manifest, router, trust)), secret=True)
    _write(d / MANIFEST, json.dumps(manifest, indent=2) + "\n")
    return manifest


def add(d: str | Path, name: str, role: str, kind: str | None = None) -> dict:
    """One more identity in an existing team (an operator, a viewer, a robot not in the scenario of `kind`, which
    may join a team launched open: docs/missions.md sec. 4): issued by the team's CA (DIR/ca.key), its
    DIR/<name>.json5 written, router.json5 regenerated (restart the router). Returns the manifest."""
    d = Path(d)
    manifest = load_manifest(d)
    if role == "robot":
        from mrta.sim.kinds import ROBOT_KINDS

        if kind not in ROBOT_KINDS:
            raise SecureError(f"--kind: a robot's kind, one of {', '.join(ROBOT_KINDS)} (got {kind!r})")
    else:
        parse_extras([f"{name}={role}"])  # the role checked
    if not ID_RE.fullmatch(name):
        raise SecureError(f"{name!r}: a name is 1-64 characters from [A-Za-z0-9_-]")
    if name in manifest["identities"] or name in RESERVED:
        raise SecureError(f"{name!r}: the name is taken (an identity of {d}, a revoked one, or reserved)")
    try:
        root = x509.load_pem_x509_certificate((d / "ca.pem").read_bytes())
        root_key = serialization.load_pem_private_key((d / "ca.key").read_bytes(), None)
    except OSError as exc:
        raise SecureError(f"{d}: the CA's key is needed to add an identity: {exc.strerror}") from None
    ident = pki.issue(name, root, root_key)
    _write(d / "certs" / f"{name}.pem", ident.chain_pem)
    manifest["identities"][name] = role
    if kind is not None:
        manifest.setdefault("kinds", {})[name] = kind  # for the record: what it said it is when it was added
    header = (
        f"mrta secure: identity {name!r} ({role}) of team {manifest['team']!r} (scenario {manifest['scenario']}).\n"
        f"SECRET: holds its private key. Use: mrta <command> --config {name}.json5, or --secure DIR --name {name}."
    )
    _write(d / f"{name}.json5", _json5(header, identity_config(manifest, ident, pki.cert_pem(root))), secret=True)
    _router_json5(d, manifest)
    _write(d / MANIFEST, json.dumps(manifest, indent=2) + "\n")
    return manifest


def revoke(d: str | Path, name: str) -> dict:
    """Refuse identity `name` from the next router start on: out of the trust bundle and the ACL."""
    d = Path(d)
    manifest = load_manifest(d)
    if name == "router":
        raise SecureError(
            "the router's identity cannot be revoked (every process trusts the CA that issued it): "
            "run `mrta secure init` into a new directory"
        )
    if name not in manifest["identities"]:
        raise SecureError(f"{d}: no identity {name!r} (identities: {', '.join(sorted(manifest['identities']))})")
    if name not in manifest["revoked"]:
        manifest["revoked"] = sorted(manifest["revoked"] + [name])
    _router_json5(d, manifest)
    if (d / f"{name}.json5").exists():
        (d / "revoked").mkdir(exist_ok=True)
        os.replace(d / f"{name}.json5", d / "revoked" / f"{name}.json5")
    _write(d / MANIFEST, json.dumps(manifest, indent=2) + "\n")
    return manifest
