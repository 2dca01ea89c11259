"""encode_commands: a step's commands in one pass, byte for byte what encode(Command(...)) gives, or None."""

from __future__ import annotations

import math

from hypothesis import given
from hypothesis import strategies as st

from mrta.wire import Command, decode, encode
from mrta.wire.codec import encode_commands
from mrta.wire.fields import MAX_AHEAD, MAX_INT

ids = st.from_regex(r"\A[A-Za-z0-9_-]{1,64}\Z")
finite = st.floats(allow_nan=False, allow_infinity=False, width=64)
hint = st.one_of(st.none(), st.floats(-MAX_AHEAD, MAX_AHEAD, allow_nan=False))
row = st.tuples(ids, st.lists(finite, min_size=2, max_size=2), st.integers(0, MAX_INT), hint)


def _one_by_one(robots, step, u, instance, seq0, answers, issued_at, ahead) -> list:
    """The reference: each Command built, checked and encoded on its own."""
    rows = zip(robots, u, answers, ahead)
    return [encode(Command(r, step, ui, instance, seq0 + i, a, issued_at, h)) for i, (r, ui, a, h) in enumerate(rows)]


@given(
    st.lists(row, max_size=40),
    st.integers(-1, 1000),
    ids,
    st.integers(0, 2**40),
    st.floats(0.0, 2e9, allow_nan=False),
)
def test_the_payloads_are_those_of_the_commands_one_by_one(rows, step, instance, seq0, issued_at):
    robots, u, answers, ahead = ([r[i] for r in rows] for i in range(4))
    args = (robots, step, u, instance, seq0, answers, issued_at, ahead)
    payloads = encode_commands(*args)
    assert payloads == _one_by_one(*args)
    for i, p in enumerate(payloads or ()):  # and each decodes to its own command
        cmd = decode(p, Command)
        assert (cmd.robot, cmd.seq, cmd.answers, cmd.ahead) == (robots[i], seq0 + i, answers[i], ahead[i])


@given(st.sampled_from(["nan_u", "inf_u", "big_ahead", "nan_ahead", "bad_id", "int_u", "negative_answer", "seq_end"]))
def test_a_value_the_fast_path_cannot_vouch_for_gives_none(case):
    robots, u, answers, ahead, seq0 = ["r1", "r2"], [[0.1, 0.2], [0.3, 0.4]], [5, 6], [0.001, None], 0
    if case == "nan_u":
        u[1] = [math.nan, 0.0]
    elif case == "inf_u":
        u[0] = [0.0, -math.inf]
    elif case == "big_ahead":
        ahead[0] = MAX_AHEAD * 2
    elif case == "nan_ahead":
        ahead[1] = math.nan
    elif case == "bad_id":
        robots[1] = "r/2"
    elif case == "int_u":
        u[0] = [1, 0.0]  # not a Python float: left to the Command's own normalising checks
    elif case == "negative_answer":
        answers[0] = -1
    else:
        seq0 = MAX_INT - 1  # at the bound: left to the checks
    assert encode_commands(robots, -1, u, "inst1", seq0, answers, 1.0, ahead) is None


def test_mismatched_lengths_give_none():
    assert encode_commands(["r1"], -1, [], "inst1", 0, [1], 1.0, [None]) is None
