"""The unit tests' stand-ins for zenoh and the clock, in one place (`from kit import FakeSample, ...`).

FakeSample is what a subscriber callback receives (key_expr, payload, kind); FakeSession records what a
node declares and puts; ManualClock is a monotonic clock that moves only when the test says, so a test
of timeouts and watchdogs counts steps instead of racing real sleeps. Also: the fenced command blocks
the docs mark for the deploy tests (deploy_block), and wait_matched, the handshake before a real
session puts to another session's fresh subscription (a put the router takes before it knows the
subscription is dropped, which a loaded host makes likely).
"""

from __future__ import annotations

import re
import time
from pathlib import Path

PUT, DELETE = "SampleKind.PUT", "SampleKind.DELETE"  # str(zenoh.SampleKind.X), what the nodes compare


class FakeSample:
    """A zenoh.Sample as the callbacks read it."""

    def __init__(self, key, payload: bytes = b"", kind: str = PUT):
        self.key_expr, self.payload, self.kind = key, payload, kind


class FakePublisher:
    """A declared publisher: each put is recorded in its session's `puts` as (key, payload)."""

    def __init__(self, key, session: FakeSession):
        self.key, self.session = key, session

    def put(self, payload) -> None:
        self.session.puts.append((self.key, payload))

    def undeclare(self) -> None:
        self.session.log.append(("unpublish", self.key))


class FakeSubscriber:
    """A declared subscriber with a ring: the test appends samples to `items`, the node's try_recv takes them."""

    def __init__(self, key, log: list):
        self.key, self.items, self.log = key, [], log

    def try_recv(self):
        return self.items.pop(0) if self.items else None

    def undeclare(self) -> None:
        self.log.append(("undeclare", self.key))


class FakeSession:
    """zenoh.Session's put, declare_publisher and declare_subscriber, recorded (`puts`, `subs`, and `log`)."""

    def __init__(self):
        self.puts: list = []  # (key, payload), in order
        self.log: list = []  # ("declare", key), ("publish", key), ("unpublish", key), ...
        self.subs: dict = {}  # key -> its FakeSubscriber

    def declare_subscriber(self, key, handler=None, **_options) -> FakeSubscriber:
        self.log.append(("declare", key))
        self.subs[key] = FakeSubscriber(key, self.log)
        return self.subs[key]

    def declare_publisher(self, key, **_options) -> FakePublisher:
        self.log.append(("publish", key))
        return FakePublisher(key, self)

    def put(self, key, payload, **_options) -> None:
        self.puts.append((key, payload))


class ManualClock:
    """A monotonic clock (call it for the time, s) that moves only by `advance`."""

    def __init__(self, t: float = 100.0):
        self.t = t

    def __call__(self) -> float:
        return self.t

    def advance(self, dt: float) -> float:
        self.t += dt
        return self.t


def deploy_block(path: Path, name: str) -> list:
    """[(host, address, command)] of the fenced block after `<!-- deploy-test: NAME -->` in a doc."""
    text = path.read_text()
    m = re.search(rf"<!-- deploy-test: {re.escape(name)} -->\s*```\n(.*?)```", text, re.S)
    assert m, f"{path}: no deploy-test block {name!r}"
    host = addr = None
    out = []
    for line in m.group(1).splitlines():
        if h := re.fullmatch(r"# on (\S+) \((\S+)\)", line.strip()):
            host, addr = h.groups()
        elif line.strip():
            out.append((host, addr, line.strip()))
    return out


def wait_matched(*publishers, guard: float = 60.0) -> None:
    """Wait until every zenoh publisher has a matching subscriber; `guard` s is a hang guard, not a bound."""
    end = time.monotonic() + guard
    while not all(p.matching_status.matching for p in publishers):
        assert time.monotonic() < end, "no subscription ever matched the publisher"
        time.sleep(0.01)


# s, the hang guard of a short `mrta` child process (~2 s of CPU): not a speed bound. A loaded host (SCHED_IDLE,
# load 80 on 2 cores) stretches one to minutes; only a child that hangs runs into this. Below pytest's own.
CHILD_GUARD = 300.0
# s, a started mrta node's wait for its ready line (imports and compiled kernels loaded: ~3 s of CPU): a hang guard
READY_GUARD = 300.0


def scalars_by_step(path, entity: str) -> dict:
    """{step: the row's scalars} of an entity's temporal rows in a recording (.rrd) file."""
    from rerun.chunk import RrdReader

    out: dict = {}
    for chunk in RrdReader(str(path)).stream().to_chunks():
        if chunk.entity_path.lstrip("/") == entity and not chunk.is_static:
            batch = chunk.to_record_batch()
            out.update(zip(batch.column("step").to_pylist(), batch.column("Scalars:scalars").to_pylist()))
    return out


def qp_reference():
    """tests/allocator/qp_reference.py, the solver-independent reference (Clarabel and HiGHS per pair), loaded by
    path once: the tests import by path (--import-mode=importlib), so it is not importable by name."""
    import importlib.util
    import sys

    if "qp_reference" not in sys.modules:
        spec = importlib.util.spec_from_file_location(
            "qp_reference", Path(__file__).parent / "allocator" / "qp_reference.py"
        )
        assert spec is not None and spec.loader is not None
        mod = importlib.util.module_from_spec(spec)
        sys.modules["qp_reference"] = mod
        spec.loader.exec_module(mod)
    return sys.modules["qp_reference"]
