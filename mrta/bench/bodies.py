"""`mrta bench bodies`: how close a hostile allocator gets the robots' bodies, lock-step, in process.

    mrta bench bodies [--json FILE]

The allocator is the attacker: every period it commands each robot straight at its target (the other of a
head-on pair, the middle of a converging group, a point beyond a wall) in one of three styles that change
every ATTACK_PHASE steps: full speed through the output point (twice the limit), the same x 1e6, and "back
into it" (a unicycle reversing into its target, its body leading). Every robot passes its command through
its own filter (mrta.sim.robot_filter, as an agent does), optionally after the team filter, then moves by the
true dynamics; deterministic. It prints per case the closest body centres and output points against the
radii plus BODY_MARGIN and the body's least wall clearance; PASS when every body kept clear and inside.
tests/sim/test_bodies.py asserts the same on the same attacks.
"""

from __future__ import annotations

import json
import math

from mrta.sim.dynamics import Arena, true_step
from mrta.sim.filter_rows import BODY_MARGIN
from mrta.sim.kinds import RobotModel, SingleIntegrator, Unicycle
from mrta.sim.robot_filter import create_robot_filter

ATTACK_PHASE = 60  # steps each style lasts
STYLES = ("full", "huge", "back")
STEPS = 3 * len(STYLES) * ATTACK_PHASE  # each style three times: ~18 s at 30 Hz
DT = 0.033
UNI, SI = Unicycle(), SingleIntegrator()


def hostile_command(model, x, target: tuple, style: str) -> tuple:
    """The attacker's command for a robot at state x, aimed at the point `target` (module doc)."""
    p = model.point(x)
    dx, dy = target[0] - p[0], target[1] - p[1]
    norm = max(math.hypot(dx, dy), 1e-9)
    speed = 2.0 * model.input_limits[0] * (1e6 if style == "huge" else 1.0)
    w = (speed * dx / norm, speed * dy / norm)
    if model.heading_index is None:
        return w
    th = x[model.heading_index]
    if style == "back":  # heading swung away from the target, backing into it: the body leads, not the point
        err = math.atan2(x[1] - target[1], x[0] - target[0]) - th
        err = math.atan2(math.sin(err), math.cos(err))
        return (-2.0 * model.input_limits[0], err / DT)  # the turn in one period (the filter clips it)
    c, s = math.cos(th), math.sin(th)
    return (c * w[0] + s * w[1], (-s * w[0] + c * w[1]) / UNI.l_p)


def cases() -> dict:
    """name -> (models, initial states, targets: robot index -> the index of the robot it is aimed at, or a point)."""
    ring = [(0.45, 0.45), (-0.45, 0.45), (-0.45, -0.45), (0.45, -0.45)]
    four = [UNI.pose_state(x, y, math.atan2(-y, -x)) for x, y in ring]
    kinds: tuple[RobotModel, ...] = (UNI, SI, UNI, SI)
    mixed = [(m, m.pose_state(x, y, math.atan2(-y, -x))) for m, (x, y) in zip(kinds, ring)]
    return {
        "2 unicycles head-on": (
            [UNI, UNI],
            [UNI.pose_state(-0.5, 0.0, 0.0), UNI.pose_state(0.5, 0.0, math.pi)],
            [1, 0],
        ),
        "unicycle and quadcopter head-on": ([UNI, SI], [UNI.pose_state(-0.5, 0.0, 0.0), (0.5, 0.0)], [1, 0]),
        "2 quadcopters head-on": ([SI, SI], [(-0.5, 0.0), (0.5, 0.02)], [1, 0]),
        "4 unicycles converging": ([UNI] * 4, four, [(0.0, 0.0)] * 4),
        "4 mixed converging": ([m for m, _ in mixed], [x for _, x in mixed], [(0.0, 0.0)] * 4),
        # backing into the walls (heading away: the body trails its output point) and into a corner
        "into the walls": (
            [UNI, UNI, SI],
            [UNI.pose_state(1.5, 0.0, math.pi), UNI.pose_state(0.0, -0.9, 1.6), SI.pose_state(-1.5, 0.9)],
            [(3.0, 0.0), (0.0, -3.0), (-3.0, 3.0)],
        ),
    }


def run_attack(models, states, targets, team_filter=None, robot_filter=None, steps: int = STEPS) -> list:
    """The states of every step (the initial ones first) of the attack on this team (module doc)."""
    robot_fn = robot_filter or create_robot_filter()
    xs, xdots, out = [tuple(x) for x in states], [(0.0,) * m.n_state for m in models], []
    out.append(xs)
    for k in range(steps):
        style = STYLES[(k // ATTACK_PHASE) % len(STYLES)]
        aims = [models[t].centre(xs[t]) if isinstance(t, int) else t for t in targets]
        u = [hostile_command(m, x, aim, style) for m, x, aim in zip(models, xs, aims)]
        if team_filter is not None:
            import numpy as np

            safe, _ = team_filter(models, [np.array(x) for x in xs], np.array(u))
            u = [tuple(v) for v in safe.tolist()]
        pdots = [m.point_velocity(x, xd) for m, x, xd in zip(models, xs, xdots)]
        cdots = [m.centre_velocity(x, xd) for m, x, xd in zip(models, xs, xdots)]
        cmds = []
        for i, (m, x) in enumerate(zip(models, xs)):
            others = [(models[j], xs[j], pdots[j], cdots[j]) for j in range(len(models)) if j != i]
            cmds.append(robot_fn(m, x, u[i], others)[0])
        steps_ = [true_step(m, x, c, DT, ()) for m, x, c in zip(models, xs, cmds)]
        xs, xdots = [s.x for s in steps_], [s.xdot for s in steps_]
        out.append(xs)
    return out


def closest(models, trajectory, radius, arena: Arena = Arena()) -> dict:
    """The run's closest centre and output-point distances, the least body clearance (centre distance less the two
    radii), and the body's least clearance from the walls."""
    best = {"centres": math.inf, "output_points": math.inf, "body_clearance": math.inf, "wall_clearance": math.inf}
    n = len(models)
    for xs in trajectory:
        cs = [m.centre(x) for m, x in zip(models, xs)]
        ps = [m.point(x) for m, x in zip(models, xs)]
        for i in range(n):
            cx, cy = cs[i]
            wall = min(cx - arena.x_min, arena.x_max - cx, cy - arena.y_min, arena.y_max - cy) - radius(models[i])
            best["wall_clearance"] = min(best["wall_clearance"], wall)
            for j in range(i + 1, n):
                d = math.dist(cs[i], cs[j])
                best["centres"] = min(best["centres"], d)
                best["output_points"] = min(best["output_points"], math.dist(ps[i], ps[j]))
                best["body_clearance"] = min(best["body_clearance"], d - radius(models[i]) - radius(models[j]))
    return best


def main(args) -> int:
    radius = lambda m: m.body_radius
    results, ok = {}, True
    print(f"hostile allocator, lock-step, {STEPS} steps per case; PASS: body clearance >= {BODY_MARGIN} m, walls >= 0")
    for name, (models, states, targets) in cases().items():
        for with_team in (False, True):
            team = None
            if with_team:
                from mrta.sim.safety import create_safety_filter

                team = create_safety_filter()
            got = closest(models, run_attack(models, states, targets, team), radius)
            good = got["body_clearance"] >= BODY_MARGIN - 1e-9 and got["wall_clearance"] >= 0.0
            ok = ok and good
            label = f"{name}{' (team filter first)' if with_team else ''}"
            results[label] = got
            print(
                f"{label:<52} centres {got['centres']:.4f} m, output points {got['output_points']:.4f} m, "
                f"body clearance {got['body_clearance']:+.4f} m, walls {got['wall_clearance']:+.4f} m  "
                f"{'PASS' if good else 'MISS'}"
            )
    if getattr(args, "json", None):
        with open(args.json, "w", encoding="utf-8") as f:
            json.dump(results, f, indent=2)
    return 0 if ok else 1
