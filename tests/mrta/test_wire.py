"""mrta.wire: round trips for every message, and every rejection reason."""

from __future__ import annotations

import math
import struct
import threading

import msgpack
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from kit import FakeSample

from mrta import wire
from mrta.wire import (
    Allocation,
    Command,
    DropCounter,
    Heartbeat,
    Keys,
    Psi,
    RobotState,
    Specializations,
    WireError,
    decode,
    decode_sample,
    encode,
    parse_key,
    robot_id_from_key,
)

# --- strategies for random valid messages ------------------------------------

ids = st.from_regex(r"\A[A-Za-z0-9_-]{1,64}\Z")
finite = st.floats(allow_nan=False, allow_infinity=False, width=64)
steps = st.integers(-1, 2**53)
counts = st.integers(0, 2**53)


def vec(n):
    return st.lists(finite, min_size=n, max_size=n)


@st.composite
def robot_states(draw):
    kind = draw(st.sampled_from(sorted(wire.KINDS)))
    n = wire.KINDS[kind]
    return RobotState(
        draw(ids), draw(steps), draw(counts), draw(finite), kind, draw(vec(n)), draw(vec(n)), draw(vec(2))
    )


commands = st.builds(
    Command, ids, steps, vec(2), ids, counts, counts, finite, st.none() | st.floats(-wire.MAX_AHEAD, wire.MAX_AHEAD)
)
heartbeats = st.builds(Heartbeat, ids, st.sampled_from(wire.ROLES), counts, finite)


@st.composite
def psis(draw):
    n = draw(st.sampled_from([2, 3]))
    verts = draw(st.lists(vec(n), min_size=2**n, max_size=2**n))
    return Psi(draw(ids), draw(steps), draw(counts), draw(vec(n)), verts, draw(counts), draw(counts))


@st.composite
def allocations(draw):
    robots = draw(st.lists(ids, max_size=8, unique=True))
    tasks = draw(st.lists(ids, max_size=8, unique=True))
    top = [draw(st.sampled_from(tasks + [""])) for _ in robots]
    status = draw(st.sampled_from(["optimal", "infeasible", "error: ValueError"]))
    return Allocation(draw(steps), draw(finite), robots, tasks, top, status, draw(st.none() | finite))


@st.composite
def specializations(draw):
    robots = draw(st.lists(ids, max_size=8, unique=True))
    tasks = draw(st.lists(ids, max_size=8, unique=True))
    s = [draw(st.lists(st.floats(0, 1), min_size=len(tasks), max_size=len(tasks))) for _ in robots]
    return Specializations(draw(steps), draw(finite), robots, tasks, s)


any_message = st.one_of(robot_states(), commands, allocations(), psis(), specializations(), heartbeats)


@settings(max_examples=200, deadline=None)
@given(any_message)
def test_round_trip_every_type(msg):
    data = encode(msg)
    assert decode(data, type(msg)) == msg
    assert decode(data, None) == msg
    # with the key it belongs on, the key check passes too
    assert decode(data, type(msg), Keys("team-1").for_message(msg)) == msg
    assert encode(decode(data, type(msg))) == data  # canonical: re-encoding is identical


def test_numpy_and_int_inputs_are_normalised():
    m = RobotState("r1", 3, 9, 1, "unicycle", np.array([0.1, 0.2, 0.3]), np.zeros(3), [0, 1])
    assert m.x == (0.1, 0.2, 0.3) and m.u == (0.0, 1.0) and isinstance(m.t, float)
    assert all(isinstance(v, float) for v in m.xdot)
    s = Specializations(0, 0.0, ["a", "b"], ["t1"], np.array([[1.0], [0.5]]))
    assert s.s == ((1.0,), (0.5,))


def test_ints_accepted_for_floats_on_the_wire():
    # e.g. a JavaScript encoder writes 1.0 as the integer 1
    raw = msgpack.packb({"v": 2, "type": "heartbeat", "name": "a", "role": "agent", "seq": 4, "t": 1})
    assert decode(raw, Heartbeat) == Heartbeat("a", "agent", 4, 1.0) and isinstance(decode(raw, Heartbeat).t, float)


EXAMPLE_HEX = (  # docs/protocol.md quotes this payload: the encoding must not drift silently
    "8aa17602a474797065ab726f626f745f7374617465a5726f626f74a27231a4737465700ca373657105a174cb3fd8000000000000"
    "a46b696e64a8756e696379636c65a17893cb3fe0000000000000cbbfd0000000000000cb3ff8000000000000"
    "a478646f7493cb3fc0000000000000cb0000000000000000cb0000000000000000"
    "a17592cb3fc0000000000000cb0000000000000000"
)


def test_example_robot_state_is_stable():
    m = RobotState("r1", 12, 5, 0.375, "unicycle", [0.5, -0.25, 1.5], [0.125, 0.0, 0.0], [0.125, 0.0])
    assert encode(m).hex() == EXAMPLE_HEX
    assert decode(bytes.fromhex(EXAMPLE_HEX), RobotState, "mrta/default/robot/r1/state") == m


def test_the_protocol_page_quotes_what_the_encoder_writes():
    """docs/protocol.md sec. 8: its hex dumps and JSON lines are the reference encoder's bytes."""
    import json
    import re
    from pathlib import Path

    page = (Path(__file__).resolve().parents[2] / "docs" / "protocol.md").read_text(encoding="utf-8")
    dumps = [bytes.fromhex(b.replace("\n", " ")) for b in re.findall(r"```\n((?:[0-9a-f]{2}[ \n])+)```", page)]
    state = RobotState("r1", 12, 5, 0.375, "unicycle", [0.5, -0.25, 1.5], [0.125, 0.0, 0.0], [0.125, 0.0])
    cmd = Command("r1", 12, [0.125, -0.5], "5f0c2a9e41d7b388", 13, 4242, 1234.5)
    assert dumps == [encode(state), encode(cmd)]
    assert f"({len(dumps[0])} bytes)" in page and f"({len(dumps[1])} bytes)" in page
    others = [
        Allocation(12, 0.396, ["r1", "q1"], ["goal-a", "goal-b"], ["goal-a", ""], "optimal", 1.25),
        Specializations(12, 0.396, ["r1", "q1"], ["goal-a", "goal-b"], [[1.0, 0.0], [0.5, 1.0]]),
        Psi("r1", 12, 4242, [0.5, -0.25], [[-0.1, -0.1], [0.1, -0.1], [-0.1, 0.1], [0.1, 0.1]], 3, 250),
        Heartbeat("allocator", "allocator", 7, 1234.5),
    ]
    block = page[page.index("The other types, as the reference encoder writes them") :]
    lines = re.sub(r"\n ", "", block.split("```")[1]).strip().splitlines()
    assert [json.loads(line) for line in lines] == [msgpack.unpackb(encode(m)) for m in others]


def test_v1_messages_are_dropped_as_bad_version():
    v1 = bytes.fromhex(  # protocol v1's example robot_state (no seq)
        "89a17601a474797065ab726f626f745f7374617465a5726f626f74a27231a4737465700ca174cb3fd8000000000000"
        "a46b696e64a8756e696379636c65a17893cb3fe0000000000000cbbfd0000000000000cb3ff8000000000000"
        "a478646f7493cb3fc0000000000000cb0000000000000000cb0000000000000000a17592cb3fc0000000000000cb0000000000000000"
    )
    assert reason(v1) == "bad_version"


# --- rejections ---------------------------------------------------------------

GOOD = RobotState("r1", 7, 40, 0.231, "unicycle", [0.1, -0.2, 1.5], [0.0, 0.01, 0.0], [0.1, 0.5])


def body(**changes):
    b = {
        "v": 2,
        "type": "robot_state",
        "robot": "r1",
        "step": 7,
        "seq": 40,
        "t": 0.231,
        "kind": "unicycle",
        "x": [0.1, -0.2, 1.5],
        "xdot": [0.0, 0.01, 0.0],
        "u": [0.1, 0.5],
    }
    for k, v in changes.items():
        if v is ...:
            del b[k]
        else:
            b[k] = v
    return msgpack.packb(b, use_bin_type=True)


def reason(payload, typ=RobotState, key=None, **kw):
    with pytest.raises(WireError) as e:
        decode(payload, typ, key, **kw)
    assert e.value.reason in wire.REASONS
    return e.value.reason


def test_body_helper_makes_a_valid_message():
    assert decode(body(), RobotState) == GOOD


@pytest.mark.parametrize(
    "payload",
    [
        b"\xc1",
        b"\xff\xfe garbage",
        b"\x93\x01",
        bytes(range(256)),
        b"\x81\x01\x02",
        msgpack.packb({"v": 2}) + b"trailing",
        b"\x82\xa1v\x01\xa1v\x01",  # duplicate key
        msgpack.packb(msgpack.ExtType(5, b"xx")),
        msgpack.packb({"v": 1, "x": b"bin"}),
    ],
)
def test_undecodable(payload):
    assert reason(payload) == "undecodable"


def _nested(depth: int, leaf=1):
    v = leaf
    for _ in range(depth):
        v = [v]
    return v


@pytest.mark.parametrize("field", ["v", "type", "robot", "step", "t", "kind", "x", "u"])
def test_deep_nesting_is_its_own_reason_and_never_recursion(field):
    """A 1 KB payload nested 1000 deep in any field: `too_deep`, never a RecursionError or a repr."""
    payload = body(**{field: _nested(1000)})
    assert len(payload) < 1200
    with pytest.raises(WireError) as e:
        decode(payload, RobotState)
    assert e.value.reason == "too_deep" and len(str(e.value)) < 200
    assert reason(b"\x91" * 5000) == "too_deep"  # deeper than the unpacker's own stack
    assert reason(body(x=[_nested(4, 0.0), 0.0, 0.0])) == "too_deep"  # a value nesting deeper than a message
    assert reason(body(x=[[0.0], 0.0, 0.0])) == "bad_field"  # shallow: an ordinary wrong type


def test_error_details_never_echo_the_payload():
    secret = "A" * 200
    for payload in (body(v=secret), body(type=secret), body(robot=secret), body(kind=secret)):
        with pytest.raises(WireError) as e:
            decode(payload, RobotState)
        assert "AAAA" not in str(e.value)


def test_not_bytes_and_empty():
    assert reason("a string") == "undecodable"
    assert reason(b"") == "empty"


@pytest.mark.parametrize(
    "header",
    [
        b"\xdd\xff\xff\xff\xff",  # array32 claiming 4 G items
        b"\xdc\xff\xff",  # array16 claiming 65535 items
        b"\xdf\xff\xff\xff\xff",  # map32
        b"\xdb\xff\xff\xff\xff",  # str32
        b"\xc6\xff\xff\xff\xff",  # bin32
        b"\x89\xa1v\x01\xa1x\xdd\x7f\xff\xff\xff",  # huge array inside a valid-looking map
    ],
)
def test_huge_declared_length_is_rejected_without_allocating(header):
    assert reason(header + b"\x00" * 16) == "undecodable"


def test_oversize_payload_checked_before_unpacking():
    assert reason(b"\x00" * (wire.MAX_PAYLOAD_BYTES + 1)) == "too_large"
    assert reason(body(), max_bytes=10) == "too_large"


def test_encode_refuses_oversize():
    n = 400  # 400 x 400 float64 = 1.4 MB > MAX_PAYLOAD_BYTES
    ids_ = [f"id{i}" for i in range(n)]
    with pytest.raises(WireError, match="too_large"):
        encode(Specializations(0, 0.0, ids_, ids_, np.full((n, n), 0.5)))


@pytest.mark.parametrize("payload", [msgpack.packb([1, 2]), msgpack.packb(3), msgpack.packb("v")])
def test_not_a_map(payload):
    assert reason(payload) == "not_a_map"


@pytest.mark.parametrize("v", [..., 0, 1, 3, "2", 2.0, True, None, [2]])
def test_bad_version(v):
    assert reason(body(v=v)) == "bad_version"


@pytest.mark.parametrize("tag", [..., "command", "nope", 3, None])
def test_bad_type(tag):
    assert reason(body(type=tag)) == "bad_type"


def test_missing_and_extra_fields():
    assert reason(body(u=...)) == "missing_field"
    assert reason(body(extra=1)) == "extra_field"


@pytest.mark.parametrize(
    "changes",
    [
        dict(step=1.0),
        dict(step=True),
        dict(step="7"),
        dict(t="now"),
        dict(t=None),
        dict(x="abc"),
        dict(x=[0.1, "a", 0.3]),
        dict(u={"a": 1}),
        dict(robot=5),
        dict(kind=3),
        dict(x=[True, 0.0, 0.0]),
    ],
)
def test_ill_typed(changes):
    assert reason(body(**changes)) == "bad_field"


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
@pytest.mark.parametrize("field", ["t", "x", "xdot", "u"])
def test_non_finite(field, bad):
    value = bad if field == "t" else {"x": [0, bad, 0], "xdot": [bad, 0, 0], "u": [0, bad]}[field]
    assert reason(body(**{field: value})) == "non_finite"


def test_non_finite_float32_and_other_types():
    # a float32 NaN (0xca) written by a C client
    raw = body(t=0.0).replace(b"\xa1t\xcb" + struct.pack(">d", 0.0), b"\xa1t\xca" + b"\x7f\xc0\x00\x00")
    assert reason(raw) == "non_finite"
    alloc = Allocation(0, 0.0, ["r1"], ["a"], ["a"], "optimal", 1.0)
    raw = encode(alloc).replace(struct.pack(">d", 1.0), struct.pack(">d", math.nan))
    assert reason(raw, Allocation) == "non_finite"


@pytest.mark.parametrize(
    "changes",
    [
        dict(x=[0.0, 0.0]),
        dict(xdot=[0.0, 0.0]),
        dict(u=[0.0, 0.0, 0.0]),
        dict(u=[]),
        dict(kind="single_integrator"),  # x has 3 entries, a single integrator 2
    ],
)
def test_wrong_shapes(changes):
    assert reason(body(**changes)) == "bad_shape"


def test_wrong_shapes_in_other_types():
    good = encode(Psi("r1", 0, 3, [0.0, 0.0], [[0.0, 0.0]] * 4, 1, 10))
    d = msgpack.unpackb(good)
    for bad in ([[0.0, 0.0]] * 8, [[0.0, 0.0, 0.0]] * 4, [[0.0]] * 4):
        assert reason(msgpack.packb({**d, "vertices": bad}), Psi) == "bad_shape"
    assert reason(msgpack.packb({**d, "x": [0.0] * 4}), Psi) == "bad_shape"
    s = msgpack.unpackb(encode(Specializations(0, 0.0, ["a", "b"], ["t"], [[1.0], [0.0]])))
    assert reason(msgpack.packb({**s, "s": [[1.0]]}), Specializations) == "bad_shape"
    assert reason(msgpack.packb({**s, "s": [[1.0, 0.0], [0.0, 0.0]]}), Specializations) == "bad_shape"
    a = msgpack.unpackb(encode(Allocation(0, 0.0, ["a", "b"], ["t"], ["t", ""], "optimal", None)))
    assert reason(msgpack.packb({**a, "top": ["t"]}), Allocation) == "bad_shape"


@pytest.mark.parametrize("changes", [dict(step=-2), dict(kind="boat"), dict(step=2**53 + 1)])
def test_out_of_range(changes):
    assert reason(body(**changes)) == "out_of_range"


def test_out_of_range_other_types():
    s = msgpack.unpackb(encode(Specializations(0, 0.0, ["a"], ["t", "u"], [[1.0, 0.0]])))
    for bad in ([[1.0000001, 0.0]], [[0.5, -1e-12]]):
        assert reason(msgpack.packb({**s, "s": bad}), Specializations) == "out_of_range"
    with pytest.raises(WireError, match="out_of_range"):
        Heartbeat("x", "god", 0, 0.0)
    with pytest.raises(WireError, match="out_of_range"):  # top task must be listed
        Allocation(0, 0.0, ["r1"], ["a"], ["b"], "optimal", 0.0)
    with pytest.raises(WireError, match="out_of_range"):  # status must be short and plain
        Allocation(0, 0.0, ["r1"], ["a"], ["a"], "x" * 65, 0.0)
    with pytest.raises(WireError, match="out_of_range"):
        Command("r1", 0, [0, 0], "a1", -1, 0, 0.0)
    with pytest.raises(WireError, match="out_of_range"):
        Command("r1", 0, [0, 0], "a1", 0, -1, 0.0)
    with pytest.raises(WireError, match="bad_id"):
        Command("r1", 0, [0, 0], "a/1", 0, 0, 0.0)


@pytest.mark.parametrize("bad_id", ["", "a" * 65, "r 1", "r/1", "r*", "ü", "r1\n", "../x", "$r"])
def test_bad_ids(bad_id):
    assert reason(body(robot=bad_id)) == "bad_id"
    with pytest.raises(WireError, match="bad_id"):
        Allocation(0, 0.0, ["ok", bad_id], [], ["", ""], "optimal", None)


def test_duplicate_ids_rejected():
    with pytest.raises(WireError, match="bad_id"):
        Specializations(0, 0.0, ["a", "a"], ["t"], [[0.0], [0.0]])


def test_spoofed_robot_id():
    k = Keys("team")
    assert decode(body(), RobotState, k.state("r1")) == GOOD
    assert reason(body(), RobotState, k.state("r2")) == "spoofed"
    cmd = encode(Command("r1", 0, [0.0, 0.0], "a1", 1, 0, 0.0))
    assert reason(cmd, Command, k.cmd("r9")) == "spoofed"
    psi = encode(Psi("r1", 0, 0, [0.0, 0.0], [[0.0, 0.0]] * 4, 1, 10))
    assert reason(psi, Psi, k.psi("r9")) == "spoofed"
    hb = encode(Heartbeat("alloc", "allocator", 0, 0.0))
    assert reason(hb, Heartbeat, k.heartbeat("learner")) == "spoofed"


def test_wrong_key_for_the_type():
    k = Keys("team")
    assert reason(body(), RobotState, k.cmd("r1")) == "bad_key"  # a state on a cmd key
    assert reason(body(), RobotState, "mrta/team/robot/r1") == "bad_key"
    assert reason(body(), RobotState, "other/team/robot/r1/state") == "bad_key"
    assert reason(encode(Specializations(0, 0.0, [], [], [])), Specializations, k.allocation) == "bad_key"


def test_known_robots():
    assert reason(body(), known_robots={"r2"}) == "unknown_robot"
    assert decode(body(), RobotState, known_robots={"r1", "r2"}) == GOOD
    a = encode(Allocation(0, 0.0, ["r1", "r3"], ["a"], ["a", ""], "optimal", 2.0))
    assert reason(a, Allocation, known_robots={"r1"}) == "unknown_robot"
    # a team's kinds (robot id -> kind): a state must be of its robot's kind
    assert decode(body(), RobotState, known_robots={"r1"}, kinds={"r1": "unicycle"}) == GOOD
    assert reason(body(), kinds={"r1": "single_integrator"}) == "out_of_range"
    assert reason(body(), known_robots={"r2": "unicycle"}, kinds={"r2": "unicycle"}) == "unknown_robot"


@pytest.mark.parametrize(
    "field, value, why",
    [
        ("x", (0.0, math.nan, 0.0), "non_finite"),
        ("xdot", (math.inf, 0.0, 0.0), "non_finite"),
        ("u", (0.0, -math.inf), "non_finite"),
        ("x", (1e308, 1e308, 0.0), None),
        ("x", (0.0, True, 0.0), "bad_field"),
        ("u", (0.0, 0.0, 0.0), "bad_shape"),
        ("x", (0.0, 0.0), "bad_shape"),
        ("t", math.nan, "non_finite"),
        ("step", -2, "out_of_range"),
        ("seq", True, "bad_field"),
        ("robot", "r 1", "bad_id"),
        ("kind", "car", "out_of_range"),
    ],
)
def test_a_state_built_from_a_bodys_tuples_passes_the_checks_a_decoded_one_does(field, value, why):
    # the agent builds its own state from tuples of floats (the checks' fast path): nothing unchecked goes out
    fields = {
        **dict(robot="r1", step=-1, seq=7, t=0.5, kind="unicycle", x=(0.1, 0.2, 0.3), xdot=(0.0,) * 3, u=(0.0, 0.0)),
        field: value,
    }
    if why is None:
        msg = RobotState(**fields)
        assert getattr(msg, field) == value and decode(encode(msg), RobotState) == msg
        return
    with pytest.raises(WireError) as e:
        RobotState(**fields)
    assert e.value.reason == why
    wire_body = {
        "v": 2,
        "type": "robot_state",
        **{k: list(v) if isinstance(v, tuple) else v for k, v in fields.items()},
    }
    assert reason(msgpack.packb(wire_body)) == why


def test_construction_validates_too():
    with pytest.raises(WireError, match="non_finite"):
        RobotState("r1", 0, 0, 0.0, "unicycle", [0.0, math.nan, 0.0], [0.0] * 3, [0.0] * 2)
    with pytest.raises(WireError, match="non_finite"):
        Command("r1", 0, [10**400, 0], "a1", 0, 0, 0.0)
    with pytest.raises(WireError, match="bad_shape"):
        Psi("r1", 0, 0, [0.0, 0.0, 0.0], [[0.0] * 3] * 4, 0, 0)
    with pytest.raises(TypeError):
        encode({"v": 1})


# --- samples, keys, drop counter ------------------------------------------------


def test_decode_sample_and_delete():
    k = Keys("t")
    assert decode_sample(FakeSample(k.state("r1"), body()), RobotState) == GOOD
    with pytest.raises(WireError, match="empty"):
        decode_sample(FakeSample(k.state("r1"), b"", "SampleKind.DELETE"), RobotState)
    with pytest.raises(WireError, match="spoofed"):
        decode_sample(FakeSample(k.state("r2"), body()), RobotState)


def test_keys_and_parsing():
    k = Keys("lab-1")
    assert k.state("r1") == "mrta/lab-1/robot/r1/state"
    assert k.cmd("r1") == "mrta/lab-1/robot/r1/cmd"
    assert k.psi("r1") == "mrta/lab-1/psi/r1"
    assert k.allocation == "mrta/lab-1/allocation"
    assert k.specialization == "mrta/lab-1/specialization"
    assert k.heartbeat("alloc") == "mrta/lab-1/heartbeat/alloc"
    assert k.alive("agent", "r1", "0f3a") == "mrta/lab-1/alive/agent/r1/0f3a"
    assert k.all_states == "mrta/lab-1/robot/*/state" and k.all_alive() == "mrta/lab-1/alive/**"
    assert k.all_alive("agent") == "mrta/lab-1/alive/agent/*/*"
    assert parse_key(k.state("r1")) == ("lab-1", "state", "r1", None, None, None)
    assert parse_key(k.alive("learner", "gp", "x1")) == ("lab-1", "alive", "gp", "learner", "x1", None)
    assert parse_key(k.allocation) == ("lab-1", "allocation", None, None, None, None)
    assert robot_id_from_key(k.cmd("r7")) == "r7" and robot_id_from_key(k.psi("q2")) == "q2"
    # the cell keys (real time: a state's copy on its output point's cell, agents/cells.py)
    assert k.near("r1", (-3, 0)) == "mrta/lab-1/near/-3/0/r1" and k.near_cell((2, -1)) == "mrta/lab-1/near/2/-1/*"
    assert k.near_own("r1") == "mrta/lab-1/near/*/*/r1" and k.all_near == "mrta/lab-1/near/**"
    assert parse_key(k.near("r1", (-3, 12))) == ("lab-1", "near", "r1", None, None, (-3, 12))
    assert robot_id_from_key(k.near("q2", (0, 0))) == "q2"
    for cell in [(1.5, 0), (0, 10**7), (1,), "1/2", (True, 0)]:
        with pytest.raises(WireError):
            k.near("r1", cell)
    for bad in [
        "mrta/lab-1/near/1/2",
        "mrta/lab-1/near/1/x/r1",
        "mrta/lab-1/near/-0/1/r1",
        "mrta/lab-1/near/01/1/r1",
        "mrta/lab-1/near/1/99999999/r1",
        "mrta/lab-1/near/1/1/r 1",
    ]:
        with pytest.raises(WireError, match="bad_key"):
            parse_key(bad)
    for bad in [
        "",
        "mrta",
        "mrta/lab-1",
        "mrta/lab-1/robot/r1",
        "mrta/lab 1/tick",
        "mrta/lab-1/robot/*/state",
        "mrta/lab-1/alive/god/x/1",
        "x/lab-1/tick",
        "mrta/lab-1/tick",  # no tick topic (unused, removed)
        "mrta/lab-1/alive/agent/r1",
        "mrta/lab-1/alive/agent/r1/a.b",
    ]:  # v1 tokens had no instance
        with pytest.raises(WireError, match="bad_key"):
            parse_key(bad)
    with pytest.raises(WireError, match="bad_key"):
        robot_id_from_key(k.allocation)
    with pytest.raises(WireError):
        Keys("bad/team")
    with pytest.raises(WireError):
        k.state("r/1")


def test_parsed_keys_are_remembered_and_bounded_and_rejections_never_are():
    """parse_key remembers concrete keys (a receiver sees the same few at every message), at most KEYS_KEPT of
    them whatever arrives; a rejected key is rejected again every time (nothing about it is kept)."""
    k = Keys("lab-1")
    first = parse_key(k.state("r1"))
    assert parse_key(k.state("r1")) is first  # the remembered one
    for i in range(wire.KEYS_KEPT + 10):
        parse_key(k.state(f"x{i}"))
    assert wire._parse_key.cache_info().currsize <= wire.KEYS_KEPT
    assert parse_key(k.state("r1")) == first
    for _ in range(3):
        with pytest.raises(WireError, match="bad_key"):
            parse_key("mrta/lab-1/robot/r 1/state")


def test_realtime_states_and_commands_are_batched():
    """A team's states reach each receiver within a few ms of each other, and the allocator puts a step's commands
    back to back: batched, they cost one write and one wake-up per batch (zenoh sends a batch as soon as its link
    is free). Lock-step keeps every topic express."""
    assert wire.QOS["realtime"]["state"].express is False
    assert wire.QOS["realtime"]["cmd"].express is False
    assert all(q.express for q in wire.QOS["lockstep"].values())


def test_drop_counter_counts_and_is_thread_safe():
    c = DropCounter()
    key = "mrta/t/robot/r1/state"
    assert c.decode_sample(FakeSample(key, body()), RobotState) == GOOD and c.count() == 0
    assert c.decode_sample(FakeSample(key, b"junk"), RobotState) is None
    assert c.decode_sample(FakeSample(Keys("t").state("r2"), body()), RobotState, topic="state") is None
    assert c.decode_sample(FakeSample("mrta/t/robot/r1/state", b"", "SampleKind.DELETE"), RobotState) is None
    assert c.snapshot() == {("robot_state", "undecodable"): 1, ("state", "spoofed"): 1, ("robot_state", "empty"): 1}

    def hammer():
        for _ in range(1000):
            c.drop("cmd", "non_finite")

    threads = [threading.Thread(target=hammer) for _ in range(8)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert c.count("cmd") == 8000 and c.count(reason="non_finite") == 8000 and c.count() == 8003


def test_qos_table_covers_every_topic():
    for mode in ("lockstep", "realtime"):
        assert set(wire.QOS[mode]) == set(wire.TOPIC_OF.values())
        for q in wire.QOS[mode].values():
            assert q.congestion in ("drop", "block")


def test_command_ahead_is_optional_and_omitted_when_none():
    """The event schedule's phase hint: absent from the map when None, so such a command is byte for byte
    what v2 senders wrote before the field (and v2 receivers from before it accept it); present, it
    round-trips and is bounded."""
    old = Command("r1", -1, [0.125, -0.5], "5f0c2a9e41d7b388", 13, 4242, 1234.5)
    body = msgpack.unpackb(encode(old))
    assert "ahead" not in body
    legacy = msgpack.packb(
        {
            "v": 2,
            "type": "command",
            "robot": "r1",
            "step": -1,
            "u": [0.125, -0.5],
            "instance": "5f0c2a9e41d7b388",
            "seq": 13,
            "answers": 4242,
            "issued_at": 1234.5,
        }
    )
    assert encode(old) == legacy and decode(legacy, Command) == old and old.ahead is None
    hinted = Command("r1", -1, [0.125, -0.5], "5f0c2a9e41d7b388", 13, 4242, 1234.5, 0.0015)
    assert decode(encode(hinted), Command).ahead == 0.0015
    assert decode(msgpack.packb({**body, "ahead": None}), Command).ahead is None


@pytest.mark.parametrize(
    "ahead, why",
    [
        (1e9, "out_of_range"),
        (-61.0, "out_of_range"),
        ("1", "bad_field"),
        (float("nan"), "non_finite"),
        (True, "bad_field"),
    ],
)
def test_an_absurd_command_ahead_is_dropped_naming_the_field(ahead, why):
    body = msgpack.unpackb(encode(Command("r1", -1, [0.0, 0.0], "a1", 1, 2, 3.0)))
    with pytest.raises(WireError) as e:
        decode(msgpack.packb({**body, "ahead": ahead}), Command)
    assert e.value.reason == why and "ahead" in str(e.value)
