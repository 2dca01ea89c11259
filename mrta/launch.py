"""Placeholder: the distributed commands (agent, allocator, router, launch) are registered here."""


def add_commands(sub) -> None:
    pass
