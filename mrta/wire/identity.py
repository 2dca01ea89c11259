"""A process's zenoh config file checked before zenoh reads it: its modes, its certificates and key, its syntax.

An identity file (`mrta secure init`'s DIR/<name>.json5, or any --config file holding a private key) is
refused when others can read or write it, as ssh refuses a private key, and so is a team directory others
can write; the message gives the chmod. A certificate or key cut short or damaged is named as such (zenoh
itself only says "Unable to connect"). zenoh's own syntax error (several lines, with the file's text) becomes
one line with the line and column.
"""

from __future__ import annotations

import argparse
import base64
import binascii
import json
import re
import stat
from pathlib import Path
from typing import Any

import zenoh

PEM = re.compile(r"-----BEGIN ([A-Z0-9 ]+)-----\s*([A-Za-z0-9+/=\s]*?)\s*-----END \1-----")
TLS_FILES = (  # zenoh's transport/link/tls keys holding PEM: inline (<key>_base64) or a file path (<key>)
    "root_ca_certificate",
    "listen_certificate",
    "listen_private_key",
    "connect_certificate",
    "connect_private_key",
)


class ConfigError(ValueError):
    """A zenoh configuration that cannot be used as asked (a conflict, a bad endpoint, a missing identity)."""


def check_private(path: Path) -> None:
    """ConfigError (with the chmod that fixes it) if others may read or write `path` or write its directory."""
    path = Path(path)
    directory = path.resolve().parent
    mode = stat.S_IMODE(directory.stat().st_mode)
    if mode & 0o022 and not mode & stat.S_ISVTX:
        raise ConfigError(f"{directory}: others can write this directory (mode {mode:04o}): chmod go-w {directory}")
    mode = stat.S_IMODE(path.stat().st_mode)
    if mode & 0o077:
        raise ConfigError(
            f"{path}: holds a private key and others can read or write it (mode {mode:04o}): chmod 600 {path}"
        )


def holds_private_key(path: Path) -> bool:
    try:
        return "private_key" in Path(path).read_text(encoding="utf-8", errors="replace")
    except OSError:
        return False


def _der_whole(der: bytes) -> bool:
    """Whether `der` is one complete DER SEQUENCE (a certificate or a PKCS#8/EC key), nothing cut off."""
    if len(der) < 2 or der[0] != 0x30:
        return False
    n, head = der[1], 2
    if n & 0x80:
        k = n & 0x7F
        if k == 0 or k > 4 or len(der) < 2 + k:
            return False
        n, head = int.from_bytes(der[2 : 2 + k], "big"), 2 + k
    return len(der) == head + n


def pem_problem(data: bytes) -> str | None:
    """Why `data` is not a whole PEM certificate chain or key (cut short, damaged), or None."""
    text = data.decode("ascii", errors="replace")
    blocks = PEM.findall(text)
    if not blocks or text.count("-----BEGIN") != len(blocks):
        return "cut short or damaged: a PEM block without its END line"
    for kind, body in blocks:
        try:
            der = base64.b64decode("".join(body.split()), validate=True)
        except (binascii.Error, ValueError):
            return f"damaged: the {kind.lower()} is not base64"
        if not _der_whole(der):
            return f"cut short or damaged: the {kind.lower()} is incomplete"
    return None


def inline_pem(text: str) -> dict[str, str]:
    """The `<key>_base64` values of TLS_FILES in a config file's text (zenoh's API hides them: secrets)."""
    out = {}
    for key in TLS_FILES:
        m = re.search(rf"""["']?{key}_base64["']?\s*:\s*["']([^"']*)["']""", text)
        if m:
            out[f"{key}_base64"] = m.group(1)
    return out


def check_tls(tls: Any, where: str) -> None:
    """ConfigError naming the key of the first certificate or key in zenoh's `transport/link/tls` section that
    is cut short or damaged (inline base64 or a file)."""
    if not isinstance(tls, dict):
        return
    for key in TLS_FILES:
        inline, path = tls.get(f"{key}_base64"), tls.get(key)
        if isinstance(inline, str):
            name = f"{where}transport/link/tls/{key}_base64"
            try:
                data = base64.b64decode(inline, validate=True)
            except (binascii.Error, ValueError):
                raise ConfigError(f"{name}: cut short or damaged: not base64") from None
        elif isinstance(path, str):
            name = f"{where}transport/link/tls/{key} ({path})"
            try:
                data = Path(path).read_bytes()
            except OSError as exc:
                raise ConfigError(f"{name}: cannot read: {exc.strerror}") from None
        else:
            continue
        why = pem_problem(data)
        if why is not None:
            raise ConfigError(f"{name}: {why}")


def parse_error(path: str, message: str) -> str:
    """zenoh's error for a file it cannot parse, as one line: the file, the line and column, what was expected
    (never the file's text: it may hold a key)."""
    at = re.search(r"-->\s*(\d+):(\d+)", message)
    expected = re.search(r"=\s*(expected [^\n]*?)(?: at /|\n|$)", message)
    if at:
        return f"{path}: line {at.group(1)} column {at.group(2)}: not valid JSON5" + (
            f" ({expected.group(1)}; cut short?)" if expected else ""
        )
    return f"{path}: " + " ".join(message.split(" at /")[0].split(": {")[0].split())[:300]


def read_config(path: str | Path) -> zenoh.Config:
    """A zenoh config file, checked first (mrta.wire.identity): modes if it holds a key, then syntax, then its
    certificates and key; ConfigError in one line naming the file and the key."""
    if not Path(path).is_file():
        raise ConfigError(f"{path}: no such file")
    if holds_private_key(Path(path)):
        check_private(Path(path))
    try:
        conf = zenoh.Config.from_file(str(path))
    except zenoh.ZError as exc:
        raise ConfigError(parse_error(str(path), str(exc))) from None
    tls = json.loads(conf.get_json("transport/link/tls")) or {}
    check_tls({**tls, **inline_pem(Path(path).read_text(encoding="utf-8", errors="replace"))}, f"{path}: ")
    return conf


def identity_file(secure_dir: str | Path, name: str) -> Path:
    """DIR/<name>.json5: the zenoh config `mrta secure init` wrote for identity `name`."""
    path = Path(secure_dir) / f"{name}.json5"
    if not path.is_file():
        raise ConfigError(
            f"--secure {secure_dir}: no identity {name!r} ({path} does not exist; "
            f"`mrta secure init {secure_dir} --scenario ... --extra {name}` makes one)"
        )
    read_config(path)  # its modes, syntax and certificates, before anything starts
    return path


def config_file_of(args: argparse.Namespace, name: str | None = None) -> str | None:
    """The base config file: --config, or --secure DIR's file for `name` (default args.name); not both."""
    secure = getattr(args, "secure", None)
    if secure and args.zenoh_config:
        raise ConfigError("give --secure DIR or --config FILE, not both (--secure DIR is --config DIR/<name>.json5)")
    if secure:
        return str(identity_file(secure, name or getattr(args, "name", None) or ""))
    return str(args.zenoh_config) if args.zenoh_config is not None else None
