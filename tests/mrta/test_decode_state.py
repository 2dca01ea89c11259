"""mrta.wire.codec.decode_state, the guard's cheaper state decode, must answer exactly as decode does (the same state
or the same reason) on valid states, on every field mutated, on crafted maps (duplicate keys, extra fields, a wrong
version or type) and on truncated or random bytes."""

from __future__ import annotations

import msgpack
from hypothesis import given, settings
from hypothesis import strategies as st

from mrta.wire import RobotState, WireError, decode, encode
from mrta.wire.codec import decode_state

KINDS = {"r1": "unicycle", "r2": "single_integrator", "r3": "unicycle"}
KEYS = ["mrta/default/robot/r1/state", "mrta/default/near/0/0/r1", "mrta/default/robot/r2/state", "mrta/x/psi/r1"]


def _outcome(f, *args):
    try:
        return "ok", f(*args)
    except WireError as e:
        return "dropped", e.reason


def _same(payload, key, kinds=KINDS):
    want = _outcome(lambda: decode(payload, RobotState, key, known_robots=kinds, kinds=kinds))
    got = _outcome(lambda: decode_state(payload, key, kinds))
    assert got == want, (payload, key)
    return got


_float = st.one_of(st.floats(-3.0, 3.0), st.floats(allow_nan=True, allow_infinity=True))
_int = st.integers(-(2**63), 2**64 - 1)  # what msgpack packs
_value = st.one_of(
    st.none(),
    st.booleans(),
    _int,
    _float,
    st.text(max_size=8),
    st.lists(_float, max_size=4).map(tuple),
    st.dictionaries(st.text(max_size=3), _int, max_size=2),
)


@st.composite
def _body(draw):
    robot = draw(st.sampled_from(["r1", "r2", "r3", "r9", "bad id!"]))
    kind = draw(st.sampled_from(["unicycle", "single_integrator", "tank"]))
    n = 3 if kind == "unicycle" else 2
    vec = st.lists(st.floats(-2.0, 2.0), min_size=n, max_size=n).map(tuple)
    body = {
        "v": 1,
        "type": "robot_state",
        "robot": robot,
        "step": -1,
        "seq": draw(st.integers(0, 2**53)),
        "t": draw(st.floats(0.0, 1e6)),
        "kind": kind,
        "x": draw(vec),
        "xdot": draw(vec),
        "u": draw(st.lists(st.floats(-1.0, 1.0), min_size=2, max_size=2).map(tuple)),
    }
    if draw(st.booleans()):
        body["charge"] = draw(st.one_of(st.floats(0.0, 50.0), _value))
    for _ in range(draw(st.integers(0, 2))):  # mutate: a field's value, a field gone, one more
        name = draw(st.sampled_from([*body, "extra"]))
        op = draw(st.sampled_from(["set", "drop"]))
        if op == "drop":
            body.pop(name, None)
        else:
            body[name] = draw(st.one_of(_value, st.sampled_from([1, 2, "robot_state", "psi", True])))
    return body


@settings(max_examples=800, deadline=None, derandomize=True)
@given(_body(), st.sampled_from(KEYS))
def test_decode_state_answers_as_decode_on_mutated_maps(body, key):
    _same(msgpack.packb(body, use_bin_type=True), key)


@settings(max_examples=300, deadline=None, derandomize=True)
@given(_body(), st.sampled_from(KEYS), st.data())
def test_decode_state_answers_as_decode_on_cut_and_flipped_bytes(body, key, data):
    payload = bytearray(msgpack.packb(body, use_bin_type=True))
    i = data.draw(st.integers(0, len(payload) - 1))
    if data.draw(st.booleans()):
        payload[i] = data.draw(st.integers(0, 255))
    else:
        del payload[i:]
    _same(bytes(payload), key)


def test_decode_state_answers_as_decode_on_valid_states_and_crafted_maps():
    st_ = RobotState("r1", -1, 7, 0.5, "unicycle", (0.1, 0.2, 0.3), (0.0, 0.0, 0.0), (0.0, 0.1), 3.0)
    payload = encode(st_)
    assert _same(payload, KEYS[0]) == ("ok", st_)
    assert _same(payload, KEYS[1]) == ("ok", st_)  # its cell key
    assert _same(payload, KEYS[2]) == ("dropped", "spoofed")
    assert _same(payload, KEYS[3])[0] == "dropped"  # a psi key
    assert _same(payload, KEYS[0], {"r1": "single_integrator"})[0] == "dropped"  # the team says another kind
    assert _same(payload, KEYS[0], {"r2": "unicycle"})[0] == "dropped"  # not a robot of the team
    # a fixmap header counting one entry more than its keys (a duplicate key, shadowed in a plain dict)
    dup = bytes([payload[0] + 1]) + payload[1:] + msgpack.packb("robot") + msgpack.packb("r1")
    assert _same(dup, KEYS[0]) == ("dropped", "undecodable")
    assert _same(payload + b"\x00", KEYS[0]) == ("dropped", "undecodable")  # trailing bytes
    assert _same(b"", KEYS[0])[0] == "dropped"
    assert _same(bytearray(payload), KEYS[0]) == ("ok", st_)  # not bytes: decode's own path
