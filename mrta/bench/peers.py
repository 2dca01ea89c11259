"""What an authenticated peer can still do, in figures (issue 20), in process and lock-step (no timing).

    python -m mrta.bench.peers

One line per finding: r3 announcing l_p = 1e-13 (what the others are commanded), 20,000 random huge commands
through a robot's own filter (how many raise), a fast walk of small steps and a teleported ghost (how far and
when the receiver believes them), and an alternating robot_info flood (log lines written). Each figure is
computed from the code as it is; the tests assert the bounds, this prints the numbers.
"""

from __future__ import annotations

import io
import logging
import math
import random

import numpy as np


def lookahead_attack() -> str:
    from mrta.sim.kinds import Unicycle
    from mrta.sim.safety import create_safety_filter

    models = [Unicycle(), Unicycle(), Unicycle(l_p=1e-13), Unicycle()]
    states = [np.array([x, 0.0, 0.0]) for x in (-1.2, 0.05, 0.4, 1.2)]  # r2 driving at r3: the QP must run
    u = np.array([[0.1, 0.0], [0.2, 0.0], [0.1, 0.0], [-0.1, 0.0]])
    out, info = create_safety_filter()(models, states, u)
    moving = sum(bool(np.any(out[i] != 0.0)) for i in (0, 1, 3))
    return f"r3 announces l_p = 1e-13: {moving}/3 other robots commanded to move (status {info['status']})"


def huge_commands(n: int = 20_000) -> str:
    from mrta.sim.kinds import SingleIntegrator, Unicycle
    from mrta.sim.robot_filter import create_robot_filter

    f, rng = create_robot_filter(), random.Random(1)
    raised = bad = 0
    for i in range(n):
        m = Unicycle() if i % 2 else SingleIntegrator()
        x = (rng.uniform(-1.5, 1.5), rng.uniform(-0.9, 0.9), rng.uniform(-3, 3))[: m.n_state]
        u = tuple(rng.choice([1, -1]) * 10 ** rng.uniform(-300, 300) for _ in range(2))
        try:
            out, _ = f(m, x, u, [(Unicycle(), (x[0] + 0.2, x[1], 0.0), (0.0, 0.0))])
            bad += not all(math.isfinite(v) and abs(v) <= lim for v, lim in zip(out, m.input_limits))
        except Exception:
            raised += 1
    return f"robot filter, {n} random commands up to 1e300: {raised} raised, {bad} answered outside the limits"


def _state(seq, x, t):
    from mrta.wire import RobotState

    return RobotState("ground", -1, seq, t, "unicycle", [x, 0.0, 0.0], [0.0] * 3, [0.0, 0.0])


def fast_walk() -> str:
    from mrta.config import load_scenario
    from mrta.wire.bounds import Bounds, StateTracks

    tr = StateTracks(Bounds.from_scenario(load_scenario("exp1")), True)
    tr.check(_state(1, -1.5, 0.0), 0.0)
    best, x = -1.5, -1.5
    for k in range(1, 1201):  # 2 s at 600 states/s, 2.5 cm apart
        x += 0.025
        if tr.check(_state(1 + k, x, k / 600), k / 600) is None:
            best = x
    return f"fast walk, 600 states/s 2.5 cm apart for 2 s: believed {best + 1.5:.2f} m ({(best + 1.5) / 2:.2f} m/s)"


def ghost() -> str:
    from mrta.config import load_scenario
    from mrta.wire.bounds import Bounds, StateTracks

    dt = 0.033
    tr = StateTracks(Bounds.from_scenario(load_scenario("exp1")), True)
    for k in range(30):
        tr.check(_state(1 + k, 0.0, k * dt), k * dt)
    last = 29 * dt
    for k in range(1, 1000):
        now = last + k * dt
        if tr.check(_state(30 + k, 0.5, now), now) is None:
            return f"ghost announced 0.5 m away, 30/s: believed after {now - last:.2f} s"
    return "ghost announced 0.5 m away: never believed in 33 s"


def info_flood() -> str:
    from mrta.allocator.node.inbox import TeamInbox
    from mrta.config import load_scenario
    from mrta.wire import DropCounter, Keys, RobotInfo, encode

    sc = load_scenario("exp1")
    clock = [1000.0]
    ib = TeamInbox(sc, DropCounter(), realtime=True)
    ib.clock = lambda: clock[0]
    if hasattr(ib, "logs"):
        ib.logs.clock = ib.clock
    stream, logger = io.StringIO(), logging.getLogger("mrta.allocator")
    handler = logging.StreamHandler(stream)
    logger.addHandler(handler)
    logger.setLevel(logging.INFO)

    class Sample:
        kind = "SampleKind.PUT"

        def __init__(self, payload):
            self.key_expr, self.payload = Keys("default").info("r2"), payload

    try:
        for k in range(14_000):  # 70 s at 200/s, alternating: every one a change
            clock[0] += 0.005
            v = 0.1 if k % 2 else 0.15
            ib.on_info(Sample(encode(RobotInfo("r2", "unicycle", ("v_max",), (v,)))))
    finally:
        logger.removeHandler(handler)
    lines = stream.getvalue().count("\n")
    return f"robot_info flood, 14,000 alternating in 70 s: {lines} log lines, {ib.drops.count('info')} dropped"


def main() -> int:
    for fn in (lookahead_attack, huge_commands, fast_walk, ghost, info_flood):
        print(fn(), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
