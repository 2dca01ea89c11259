"""The body contract check a driver author runs against their own body: `mrta check-body NAME --scenario S --id R`.

Each check is a (name, passed, detail) line; `check_body` returns them all, so a pytest test can
assert on them too (`assert all(ok for _, ok, _ in check_body(body, dt))`). The motion check moves
the robot: a few centimetres forward at 0.05 m/s along its output direction, then stops it (and the
saturation check holds a full-scale command for one period: a few millimetres on a real robot).
"""

from __future__ import annotations

import math
import time
from typing import Any, cast

import numpy as np

from mrta.agents.body import BodyStep
from mrta.wire import KINDS

MOVE_SPEED = 0.05  # m/s of the output point during the motion check
MOVE_PERIODS = 15


def _finite(a, n: int) -> bool:
    a = np.asarray(a, dtype=float)
    return a.shape == (n,) and bool(np.all(np.isfinite(a)))


def check_body(body, dt: float, move: bool = True) -> list[tuple[str, bool, str]]:
    """Run the Body protocol's checks (agents/body.py, docs/driver.md) against `body`; it is stopped at the end."""
    out: list[tuple[str, bool, str]] = []

    def check(name: str, ok: bool, detail: str = "") -> bool:
        out.append((name, bool(ok), detail))
        return bool(ok)

    kind = getattr(body, "kind", None)
    model = getattr(body, "model", None)
    if not check("kind", kind in KINDS, f"{kind!r}; known: {', '.join(KINDS)}"):
        return out
    n = KINDS[cast(str, kind)]
    check(
        "model",
        model is not None and getattr(model, "kind", None) == kind and getattr(model, "n_state", 0) == n,
        f"{model!r}",
    )
    try:
        x0 = body.state()
        check("state", _finite(x0, n), f"{np.asarray(x0).tolist()} (need {n} finite numbers)")
    except Exception as exc:
        check("state", False, f"{type(exc).__name__}: {exc}")
        return out
    try:
        step = body.apply(np.zeros(2), dt)
        shape_ok = (
            isinstance(step, BodyStep)
            and _finite(step.x, n)
            and _finite(step.xdot, n)
            and _finite(step.u, 2)
            and isinstance(step.measured, bool)
        )
        check("apply returns a BodyStep", shape_ok, f"{step!r}"[:200])
    except Exception as exc:
        check("apply returns a BodyStep", False, f"{type(exc).__name__}: {exc}")
        return out
    try:
        big = body.apply(np.array([1e3, -1e3]), dt)
        u_max = np.asarray(cast(Any, model).u_max, dtype=np.float64)
        check(
            "apply saturates to the body's limits",
            bool(np.all(np.abs(big.u) <= u_max + 1e-9)),
            f"applied {np.asarray(big.u).tolist()} for [1e3, -1e3], limits {u_max.tolist()}",
        )
    finally:
        body.stop()
    _check_refusals_and_stop(body, dt, check)
    if getattr(body, "realtime_only", False):  # a real robot: apply holds u for dt
        _check_holds(body, dt, check)
    if move:
        _check_moves(body, model, n, dt, check)
    return out


def _check_refusals_and_stop(body, dt: float, check) -> None:
    for bad in (np.array([np.nan, 0.0]), np.zeros(3)):
        try:
            body.apply(bad, dt)
            check(f"apply refuses {bad.tolist()}", False, "accepted it")
        except ValueError:
            check(f"apply refuses {bad.tolist()}", True, "ValueError")
        except Exception as exc:
            check(f"apply refuses {bad.tolist()}", False, f"raised {type(exc).__name__}, expected ValueError")
    try:
        body.stop()
        body.stop()
        check("stop is idempotent", True)
    except Exception as exc:
        check("stop is idempotent", False, f"{type(exc).__name__}: {exc}")


def _check_holds(body, dt: float, check) -> None:
    t0 = time.monotonic()
    for _ in range(5):
        body.apply(np.zeros(2), dt)
    per = (time.monotonic() - t0) / 5
    check(
        "apply holds the input for dt",
        0.5 * dt <= per <= 2.0 * dt,
        f"{per * 1e3:.1f} ms per apply, dt {dt * 1e3:.1f} ms",
    )


def _check_moves(body, model, n: int, dt: float, check) -> None:
    """MOVE_PERIODS periods at MOVE_SPEED along its heading: the output point moves about as commanded."""
    x_start = np.asarray(body.state(), dtype=float)
    p0 = model.output(x_start)
    heading = (math.cos(x_start[2]), math.sin(x_start[2])) if n >= 3 else (1.0, 0.0)
    w = MOVE_SPEED * np.array(heading)
    measured = True
    for _ in range(MOVE_PERIODS):
        x = np.asarray(body.state(), dtype=float)
        step = body.apply(model.input_from_output_velocity(x, w), dt)
        measured &= step.measured
    body.stop()
    moved = model.output(np.asarray(body.state(), dtype=float)) - p0
    want = w * MOVE_PERIODS * dt
    along = float(moved @ want / (np.linalg.norm(want) ** 2))
    check(
        "moves as commanded",
        measured and 0.5 <= along <= 1.5,
        f"output point moved {np.round(moved, 4).tolist()} m for {np.round(want, 4).tolist()} m commanded",
    )


def format_report(results) -> str:
    return "\n".join(
        f"{'PASS' if ok else 'FAIL'}  {name}" + (f"  ({detail})" if detail else "") for name, ok, detail in results
    )


def cmd_check_body(args) -> int:
    """`mrta check-body NAME --scenario S --id R [--body-option K=V ...] [--no-move]`: exit 0 if every check passes."""
    from mrta.agents.bodies import make_body, parse_options
    from mrta.config import load_scenario
    from mrta.errors import UserError

    scenario = load_scenario(args.scenario)
    if args.id not in scenario.robot_ids:
        raise UserError(f"robot {args.id!r} is not in scenario {scenario.name}")
    body = make_body(args.body, scenario, args.id, parse_options(args.body_option))
    try:
        results = check_body(body, scenario.dt, move=not args.no_move)
    finally:
        body.stop()
        if hasattr(body, "close"):
            body.close()
    print(format_report(results))
    failed = sum(not ok for _, ok, _ in results)
    print(f"{len(results) - failed} passed, {failed} failed")
    return 0 if failed == 0 else 1
