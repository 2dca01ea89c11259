"""Reading the user's TOML and JSON files: one line naming the file, the line and the key for what cannot be read.

Before a parser sees the text it is scanned (regular expressions, no recursion) for what the parsers
fail on with a traceback: arrays or tables nested deeper than MAX_DEPTH (tomllib and json recurse:
RecursionError) and numbers of more than MAX_DIGITS digits (int() refuses 4300: ValueError). No mrta
file nests deeper than 4.
"""

from __future__ import annotations

import json
import re
import sys
from pathlib import Path

from mrta.errors import UserError

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib


class ScenarioError(UserError, ValueError):
    """A scenario (or fault plan) file that cannot be used; the message names the key."""


SCENARIO_DIR = Path(__file__).resolve().parent / "scenarios"  # package data (deploy/scenarios links here)
MAX_DEPTH = 32
MAX_DIGITS = 100

# strings (skipped whole), comments, brackets, long digit runs; TOML first, JSON is a subset of its tokens
_TOML_TOKENS = re.compile(
    r'"""(?:[^\\]|\\.)*?"""|\'\'\'.*?\'\'\'|"(?:[^"\\\n]|\\.)*"|\'[^\'\n]*\'|#[^\n]*|[\[\]{}]'
    rf"|[0-9][0-9_]{{{MAX_DIGITS},}}",
    re.S,
)
_JSON_TOKENS = re.compile(rf'"(?:[^"\\]|\\.)*"|[\[\]{{}}]|[0-9]{{{MAX_DIGITS + 1},}}', re.S)
_TOML_KEY = re.compile(r"^\s*([A-Za-z0-9_.\"'-]{1,64})\s*=", re.M)
_JSON_KEY = re.compile(r'"([A-Za-z0-9_.-]{1,64})"\s*:')


def _where(text: str, pos: int, keys: re.Pattern) -> str:
    line = text.count("\n", 0, pos) + 1
    found = keys.findall(text, max(0, pos - 4000), pos)
    return f"line {line}" + (f" (key {found[-1].strip(chr(34) + chr(39))})" if found else "")


def check_text(text: str, json_syntax: bool = False) -> str | None:
    """Why `text` would break its parser (nesting deeper than MAX_DEPTH, a number of too many digits), or None."""
    tokens, keys = (_JSON_TOKENS, _JSON_KEY) if json_syntax else (_TOML_TOKENS, _TOML_KEY)
    depth = 0
    for m in tokens.finditer(text):
        tok = m.group()
        if tok in "[{":
            depth += 1
            if depth > MAX_DEPTH:
                return f"{_where(text, m.start(), keys)}: arrays or tables nested deeper than {MAX_DEPTH} levels"
        elif tok in "]}":
            depth = max(0, depth - 1)
        elif tok[0].isdigit():
            return f"{_where(text, m.start(), keys)}: a number of more than {MAX_DIGITS} digits"
    return None


def _read(path: Path, error: type) -> str:
    try:
        return path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        why = exc.strerror if isinstance(exc, OSError) and exc.strerror else exc
        raise error(f"{path}: cannot read: {why}") from None


def read_toml(path: Path, error: type = ScenarioError) -> dict:
    """A TOML file's tables, or `error` naming the file and the line (and key) of what is wrong."""
    text = _read(Path(path), error)
    why = check_text(text)
    if why is None:
        try:
            return tomllib.loads(text)
        except (tomllib.TOMLDecodeError, ValueError, RecursionError) as exc:  # the scan should leave none but syntax
            why = " ".join(str(exc).split())[:300]
    raise error(f"{path}: {why}")


def read_json(path: Path, error: type = UserError):
    """A JSON file's value, or `error` naming the file and the line (and key) of what is wrong."""
    text = _read(Path(path), error)
    why = check_text(text, json_syntax=True)
    if why is None:
        try:
            return json.loads(text)
        except json.JSONDecodeError as exc:
            why = f"line {exc.lineno} column {exc.colno}: invalid JSON: {exc.msg}"
        except (ValueError, RecursionError) as exc:
            why = " ".join(str(exc).split())[:300]
    raise error(f"{path}: {why}")


def shipped_scenarios() -> list:
    """The names of the scenarios shipped with the package (mrta/config/scenarios/*.toml), sorted."""
    return sorted(p.stem for p in SCENARIO_DIR.glob("*.toml"))


def resolve_path(name: str) -> Path:
    """A path, or a bare scenario name found in deploy/scenarios/."""
    path = Path(name)
    if path.exists():
        return path
    candidate = SCENARIO_DIR / (name if name.endswith(".toml") else name + ".toml")
    if candidate.exists():
        return candidate
    known = ", ".join(shipped_scenarios())
    raise ScenarioError(f"{name}: no such file, and no scenario of that name (known: {known})")
