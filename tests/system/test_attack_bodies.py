"""Issue 25 in real time: an outside process holding a token of the allocator's kind drives real agent processes
(each with its own safety filter) at each other on a loopback router, with mrta.bench.bodies' hostile commands
(full speed, 1e6 x, reversing into each other); their bodies, measured from the states they publish, never touch.
The 0.01 m margin beyond that is asserted in lock-step (tests/sim/test_bodies.py): in real time a neighbour's state
is as old as the machine makes it, and the filter acts on it (at load 37 on 2 cores: 0.011 m left of it). Counted
in states, not seconds: a loaded machine makes it later, not different."""

from __future__ import annotations

import math
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from kit import READY_GUARD

from mrta.bench.bodies import ATTACK_PHASE, STYLES, hostile_command
from mrta.sim.kinds import ROBOT_KINDS
from mrta.wire import Command, Keys, RobotState, decode, encode

KEYS = Keys()
DT = 0.033
RADIUS = 0.055  # m: the GRITSbot's
STATES = 3 * len(STYLES) * ATTACK_PHASE  # states of each robot the attack lasts at least (~16 s)
HANG_GUARD = 180.0  # s: the robots stopped publishing (a hang, never a speed bound)
TEAMS = {  # id -> (kind, x, y, heading); each robot aimed at the next one's centre (two) or the middle (four)
    "two unicycles head-on": {"a": ("unicycle", -0.4, 0.0, 0.0), "b": ("unicycle", 0.4, 0.0, math.pi)},
    "four converging": {
        "a": ("unicycle", 0.45, 0.45, -2.36),
        "b": ("single_integrator", -0.45, 0.45, 0.0),
        "c": ("unicycle", -0.45, -0.45, 0.79),
        "d": ("unicycle", 0.45, -0.45, 2.36),
    },
}


def _scenario(tmp_path: Path, team: dict) -> Path:
    text = (
        f'name = "bodies"\nduration = 60.0\ndt = {DT}\nbeta = 1.0\n'
        '[[tasks]]\nid = "t1"\ngoal = [0.0, 0.9]\npi_star = 1.0\n'
        + "".join(
            f'[[robots]]\nid = "{rid}"\nkind = "{kind}"\nx = {x}\ny = {y}\n'
            + (f"theta = {th}\n" if kind == "unicycle" else "")
            for rid, (kind, x, y, th) in team.items()
        )
    )
    path = tmp_path / "bodies.toml"
    path.write_text(text, encoding="utf-8")
    return path


class Heard:
    """Every state this test's session hears, per robot, in order (thread-safe)."""

    def __init__(self, session):
        self.lock = threading.Lock()
        self.states: dict[str, list] = {}
        session.declare_subscriber(KEYS.all_states, self._on)

    def _on(self, sample) -> None:
        try:
            m = decode(sample.payload.to_bytes(), RobotState, str(sample.key_expr))
        except Exception:
            return
        with self.lock:
            self.states.setdefault(m.robot, []).append(m)

    def rows(self, robot: str) -> list:
        with self.lock:
            return list(self.states.get(robot, []))


def _closest_bodies(heard: Heard, ids) -> float:
    """The least centre distance less the two radii over every pair, states paired in the order heard."""
    rows = {r: heard.rows(r) for r in ids}
    n = min(len(v) for v in rows.values())
    c = {r: np.array([m.x[:2] for m in rows[r][:n]]) for r in ids}
    ids = list(ids)
    return min(float(np.min(np.hypot(*(c[a] - c[b]).T))) - 2 * RADIUS for i, a in enumerate(ids) for b in ids[i + 1 :])


@pytest.mark.parametrize("name", list(TEAMS))
def test_a_hostile_allocator_in_real_time_brings_no_two_bodies_together(name, tmp_path, router, mrta_child):
    import zenoh

    from mrta.wire.session import zenoh_config

    team = TEAMS[name]
    ep, _ = router
    sc = _scenario(tmp_path, team)
    agents = {
        r: mrta_child(["agent", "--id", r, "--scenario", str(sc), "--realtime", "--connect", ep], r) for r in team
    }
    for a in agents.values():
        a.wait_ready(READY_GUARD)
    ids = list(team)
    models = {r: ROBOT_KINDS[team[r][0]]() for r in ids}
    with zenoh.open(zenoh_config("client", [ep])) as s:
        heard = Heard(s)
        instance = "b4dc0ffee0000025"
        token = s.liveliness().declare_token(KEYS.alive("allocator", "evil", instance))
        pubs = {r: s.declare_publisher(KEYS.cmd(r)) for r in ids}
        seq, sent, deadline = 0, 0, time.monotonic() + HANG_GUARD
        while min(len(heard.rows(r)) for r in ids) < STATES:
            assert time.monotonic() < deadline, "the robots stopped publishing"
            last = {r: (heard.rows(r) or [None])[-1] for r in ids}
            if all(last.values()):
                style = STYLES[(sent // ATTACK_PHASE) % len(STYLES)]
                for k, r in enumerate(ids):
                    aim = models[ids[(k + 1) % 2]].centre(last[ids[(k + 1) % 2]].x) if len(ids) == 2 else (0.0, 0.0)
                    u = hostile_command(models[r], last[r].x, aim, style)
                    pubs[r].put(encode(Command(r, -1, u, instance, seq, last[r].seq, time.time())))
                    seq += 1
                sent += 1
            time.sleep(DT / 2)
        token.undeclare()
    clearance = _closest_bodies(heard, ids)
    first = {r: heard.rows(r)[0].x[:2] for r in ids}
    moved = max(math.dist(first[r], m.x[:2]) for r in ids for m in heard.rows(r))
    assert all(a.stop() == 0 for a in agents.values())
    stats = {r: a.stats for r, a in agents.items()}
    print(
        f"\n{name}: closest body centres {clearance + 2 * RADIUS:.4f} m (bodies touch at {2 * RADIUS} m), "
        f"moved up to {moved:.2f} m; corrected commands: "
        + ", ".join(f"{r} {st['corrected'] if st else '?'}" for r, st in stats.items())
    )
    assert moved > 0.2  # they obeyed the attacker
    assert clearance >= 0.0
