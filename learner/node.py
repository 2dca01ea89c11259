"""Placeholder: the learner process (`mrta learner`) is registered here."""


def add_command(sub) -> None:
    pass
