"""A robot holds its allocator's commands to the protocol's rate (mrta.wire.bounds.Budget, injected clock): a
flooding allocator identity (compromised or buggy) gets 2 commands a period through to the decoder, the rest are
dropped undecoded and counted once each; a command a period, as a genuine allocator sends, is never dropped."""

from __future__ import annotations

from mrta.agents.node.inbox import CommandInbox
from mrta.wire import Command, DropCounter, Keys, encode
from mrta.wire.bounds import AHEAD_BASE, Budget

DT = 0.033
KEYS = Keys("default")


class Sample:
    kind = "SampleKind.PUT"

    def __init__(self, payload):
        self.key_expr, self.payload = KEYS.cmd("r1"), payload


def test_a_command_flood_is_dropped_before_decoding_and_a_genuine_stream_never():
    clock = [100.0]
    drops = DropCounter()
    inbox = CommandInbox("r1", drops, clock=lambda: clock[0], budget=Budget(2.0 / DT, AHEAD_BASE))
    payload = encode(Command("r1", -1, (0.1, 0.0), "a" * 16, 1, 5, 0.0))
    for _ in range(30):  # a genuine allocator: one command a period
        clock[0] += DT
        inbox.on_command(Sample(payload))
    assert drops.count("cmd", "over_budget") == 0
    for _ in range(30):  # 1000 commands a period (30k/s)
        clock[0] += DT
        for _ in range(1000):
            inbox.on_command(Sample(payload))
    through = 30_000 - drops.count("cmd", "over_budget")
    assert through <= AHEAD_BASE + 2 * 30 + 1
