"""The command line's shared parts: the parser class every `mrta` command uses, and the flags of several commands.

Light on purpose (argparse only): `mrta --help` and the node processes import it, never the solver.
"""

from __future__ import annotations

import argparse
from typing import Any, NoReturn

from mrta.flags import bounded

# In a help text, replaced by the names of the shipped scenarios when the help is shown (not when parsing:
# listing them imports mrta.config).
SHIPPED = "%(shipped)s"
SCENARIO_HELP = f"scenario TOML file, or the name of a shipped one ({SHIPPED}; `mrta scenarios` describes them)"
RERUN_URL = "rerun+http://127.0.0.1:9876/proxy"  # a local viewer's gRPC proxy (`rerun`'s default port)


class HelpFormatter(argparse.RawDescriptionHelpFormatter):
    """Each flag's default in its help (unless the help already states it), descriptions and epilogs as written."""

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ""
        if SHIPPED in text:
            from mrta.config import shipped_scenarios

            text = text.replace(SHIPPED, ", ".join(shipped_scenarios()))
        shown = "%(default)" in text or "default" in text.lower()
        default = action.default
        unset = default is None or default is False or default == [] or default == argparse.SUPPRESS
        if action.option_strings and not shown and not unset:
            text += " (default: %(default)s)"
        return text


def _closest(word: str, candidates: list[str]) -> str | None:
    import difflib

    found = difflib.get_close_matches(word, candidates, n=1, cutoff=0.6)
    return found[0] if found else None


class Parser(argparse.ArgumentParser):
    """argparse with suggestions: "did you mean --seed?" for a misspelled flag, command or choice.

    Its subcommands' parsers are Parsers too (add_subparsers' default parser class is the parent's), so an
    unknown flag is reported by the command it was given to, with that command's usage.
    """

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        if kwargs.get("formatter_class") in (None, argparse.HelpFormatter, argparse.RawDescriptionHelpFormatter):
            kwargs["formatter_class"] = HelpFormatter  # ours keeps descriptions as written too
        super().__init__(*args, **kwargs)
        self._commands: argparse._SubParsersAction[Parser] | None = None

    # type: ignore: typeshed spells add_subparsers as two overloads (with and without parser_class); this one
    # passes every keyword through and returns what argparse's does
    def add_subparsers(self, **kwargs: Any) -> argparse._SubParsersAction[Parser]:  # type: ignore[override]
        self._commands = super().add_subparsers(**kwargs)
        return self._commands

    def _check_value(self, action: argparse.Action, value: Any) -> None:
        if action.choices is not None and value not in action.choices:
            choices = [str(c) for c in action.choices]
            hint = _closest(str(value), choices)
            raise argparse.ArgumentError(
                action,
                f"invalid choice: {value!r} (choose from {', '.join(choices)})"
                + (f"; did you mean {hint!r}?" if hint else ""),
            )

    # type: ignore: typeshed overloads parse_args by namespace type; this one returns what argparse's does
    def parse_args(self, args: Any = None, namespace: Any = None) -> argparse.Namespace:  # type: ignore[override]
        ns, extras = self.parse_known_args(args, namespace)
        if extras:
            self._command_of(ns).unrecognized(extras)
        return ns

    def _command_of(self, ns: argparse.Namespace) -> Parser:
        """The innermost (sub)command parser `ns` was parsed by."""
        parser = self
        while parser._commands is not None:
            chosen = getattr(ns, parser._commands.dest, None)
            child = parser._commands.choices.get(chosen) if chosen is not None else None
            if not isinstance(child, Parser):
                break
            parser = child
        return parser

    def error(self, message: str) -> NoReturn:
        """A bad value of a named flag is one line naming it (`argument --steps: ...`); anything else (an unknown
        flag, a missing one) gets the command's usage too."""
        if message.startswith("argument "):
            self.exit(2, f"{self.prog}: error: {' '.join(message.split())}\n")
        super().error(message)

    def unrecognized(self, extras: list[str]) -> NoReturn:
        flags = [s for a in self._actions for s in a.option_strings if s.startswith("--")]
        hints = [_closest(e.split("=", 1)[0], flags) for e in extras if e.startswith("-")]
        hint = next((h for h in hints if h), None)
        self.error(f"unrecognized arguments: {' '.join(extras)}" + (f"; did you mean {hint}?" if hint else ""))


class VersionAction(argparse.Action):
    """`--version`: the installed distribution's version (importlib.metadata only when asked: it is not light)."""

    def __init__(self, option_strings: list[str], dest: str = argparse.SUPPRESS, **kwargs: Any) -> None:
        super().__init__(option_strings, dest, nargs=0, default=argparse.SUPPRESS, **kwargs)

    def __call__(self, parser: argparse.ArgumentParser, *_: Any) -> NoReturn:
        from importlib.metadata import PackageNotFoundError, version

        try:
            text = version("mrta")
        except PackageNotFoundError:  # run from a source tree that was never installed
            text = "unknown (not installed)"
        print(f"mrta {text}")
        parser.exit(0)


def add_online_args(p: argparse.ArgumentParser, online_help: str) -> None:
    """`--online` and `--refit-delay D` (of `mrta run` and `mrta launch`)."""
    p.add_argument("--online", action="store_true", help=online_help)
    p.add_argument(
        "--refit-delay",
        type=bounded(int, 1, 10_000),
        default=None,
        metavar="D",
        help="--online (embedded, lock-step): a refit started at step k is used from step k + D "
        "(default: the scenario's [learner] refit_delay)",
    )


def add_rerun_args(g: Any, connect_help: str, url_help: str) -> None:
    """`--rerun-connect` and `--rerun-url URL`, the one spelling of "a running Rerun viewer" in every command."""
    g.add_argument("--rerun-connect", action="store_true", help=connect_help)
    g.add_argument("--rerun-url", default=None, metavar="URL", help=f"{url_help} (implies --rerun-connect)")


def rerun_url(args: argparse.Namespace) -> str | None:
    """The running viewer to stream to: --rerun-url, else the local one with --rerun-connect, else None."""
    return args.rerun_url or (RERUN_URL if args.rerun_connect else None)
