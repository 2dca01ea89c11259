"""The floor's processes: bare zenoh with the team's traffic shape, and no project code at all.

Run by path (`python floor_node.py ROLE SETTINGS.json`, never as `-m mrta...`), so that nothing of mrta
is imported: what this costs is what zenoh, msgpack and a Python process cost on this host.

- router: a zenoh session in router mode on the endpoint;
- robot: puts a state-sized payload (its id, a period counter, its put time) on floor/state/<id> at every
  grid point t0 + k dt, and notes when each command for it arrives on floor/cmd/<id>;
- echo: the allocator's shape: at each grid point it waits for the team's states of that period (until
  `wait` s past the grid point) and puts one command-sized payload per robot, answering its newest state;
  it notes per step (k, states of period k in, its start, its last put).

Each process prints `ready` once its session is open and writes its records, as JSON, to `out` at exit.
"""

from __future__ import annotations

import json
import os
import signal
import sys
import threading
import time

import msgpack
import zenoh


def _session(settings: dict) -> zenoh.Session:
    conf = zenoh.Config()
    for key, value in settings["zenoh"].items():
        conf.insert_json5(key, json.dumps(value))
    return zenoh.open(conf)


def _start_time(settings: dict, stop: threading.Event) -> float:
    """t0 (CLOCK_MONOTONIC) from the `go` file the bench writes once every process is ready."""
    while not stop.is_set():
        try:
            with open(settings["go"], encoding="utf-8") as fh:
                return float(fh.read())
        except (OSError, ValueError):
            time.sleep(0.01)
    return time.monotonic()


def _sleep_until(t: float) -> None:
    while (left := t - time.monotonic()) > 0:
        time.sleep(left)


def router(settings: dict, stop: threading.Event) -> dict:
    with _session(settings):
        print("ready", flush=True)
        stop.wait()
    return {}


def robot(settings: dict, stop: threading.Event) -> dict:
    rid, dt, steps = settings["id"], settings["dt"], settings["steps"]
    pad = b"x" * settings["state_bytes"]
    rx: list = []
    puts: list = []
    with _session(settings) as session:
        session.declare_subscriber(
            f"floor/cmd/{rid}", lambda s: rx.append((msgpack.unpackb(s.payload.to_bytes())[1], time.monotonic()))
        )
        pub = session.declare_publisher(f"floor/state/{rid}", express=True)
        print("ready", flush=True)
        t0 = _start_time(settings, stop)
        for k in range(steps):
            _sleep_until(t0 + k * dt)
            if stop.is_set():
                break
            now = time.monotonic()
            pub.put(msgpack.packb((rid, k, now, pad)))
            puts.append((k, now))
        time.sleep(2 * dt)  # the last commands
    return {"puts": puts, "rx": rx}


def echo(settings: dict, stop: threading.Event) -> dict:
    ids, dt, steps, wait = settings["ids"], settings["dt"], settings["steps"], settings["wait"]
    pad = b"y" * settings["command_bytes"]
    latest: dict = {}
    lock, arrived = threading.Lock(), threading.Event()
    want = {"k": -1}

    def on_state(sample) -> None:
        rid, k, _, _ = msgpack.unpackb(sample.payload.to_bytes())
        with lock:
            latest[rid] = k
            if k == want["k"] and sum(1 for v in latest.values() if v == k) == len(ids):
                arrived.set()

    sent = []
    with _session(settings) as session:
        session.declare_subscriber("floor/state/*", on_state)
        pubs = {rid: session.declare_publisher(f"floor/cmd/{rid}", express=True) for rid in ids}
        print("ready", flush=True)
        t0 = _start_time(settings, stop)
        for k in range(steps):
            with lock:
                want["k"] = k
                arrived.clear()
                if sum(1 for v in latest.values() if v == k) == len(ids):
                    arrived.set()
            arrived.wait(max(0.0, t0 + k * dt + wait - time.monotonic()))
            if stop.is_set():
                break
            start = time.monotonic()
            with lock:  # late robots are answered from their last state, as the event schedule does
                answered = {rid: latest[rid] for rid in ids if rid in latest}
            for rid, answers in answered.items():
                pubs[rid].put(msgpack.packb((rid, answers, pad)))
            sent.append((k, sum(1 for v in answered.values() if v == k), start, time.monotonic()))
        time.sleep(2 * dt)
    return {"sent": sent}


ROLES = {"router": router, "robot": robot, "echo": echo}


def main() -> int:
    role, path = sys.argv[1], sys.argv[2]
    with open(path, encoding="utf-8") as fh:
        settings = json.load(fh)
    stop = threading.Event()
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    records = ROLES[role](settings, stop)
    records["project_modules"] = sorted(m for m in sys.modules if m == "mrta" or m.startswith("mrta."))  # none
    if settings.get("out"):
        tmp = settings["out"] + ".tmp"
        with open(tmp, "w", encoding="utf-8") as fh:
            json.dump(records, fh)
        os.replace(tmp, settings["out"])
    return 0


if __name__ == "__main__":
    sys.exit(main())
