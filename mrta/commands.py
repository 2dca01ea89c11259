"""Subcommands beyond solve/bench (run, launch, agent, ...), registered on the CLI parser."""
from __future__ import annotations


def add_commands(sub) -> None:
    """Register further subcommands; each module adds its own parser."""
