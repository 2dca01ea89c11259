"""The MIQP instance JSON of docs/method.md sec. 10: parsing with field-naming errors, and the solution JSON.

Extensions of the contract (all optional, absent = the MIQP as it was):
"switch_cost": number >= 0, charged per robot whose top task differs from its
previous one; per robot "previous": that task's index, or -1 for none. The needs of
docs/method.md sec. 12: "n_min", "n_max" (M integers, like pi_star), "requires" (M tables
{feature: number}), "allow_idle" (bool), per robot "capabilities" ({feature: number}). The batteries of
sec. 13 as their terms in the MIQP, per robot: "barrier" ([Lb_x, Lb_y, rb], the hard row Lb . u >= rb) and
"allowed" (M booleans: the top tasks the robot may take).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from mrta import validate
from mrta.allocator.features import feature_map
from mrta.allocator.miqp import solve
from mrta.allocator.needs import check_needs, needs_from_maps
from mrta.allocator.problem import Needs, Params, Problem, Solution
from mrta.errors import UserError


class InstanceError(UserError, ValueError):
    """A malformed instance; the message names the field."""


# What a solve can finish with, and numbers the solver's arithmetic stays finite in (every term is a product
# of at most a few of them); the paper's instances are 4-100 robots, 2-5 tasks, values of order 1.
MAX_ROBOTS, MAX_TASKS, BIG = 1000, 64, 1e6
ROBOT_FIELDS = ("Lg", "allowed", "barrier", "capabilities", "idle_w", "previous", "r", "s", "u_max")


def _number(value: Any, where: str, **bounds: Any) -> float:
    return validate.number(value, where, **bounds)


def _vector(value: Any, where: str, length: int, **bounds: Any) -> list[float]:
    return list(validate.vector(value, where, length, **bounds))


def _field(obj: dict[str, Any], key: str, where: str) -> Any:
    return validate.required(obj, key, where)


def parse_instance(data: dict[str, Any]) -> tuple[Problem, list[int] | None]:
    """An instance in the JSON contract (docs/method.md sec. 10), validated.

    Parameters
    ----------
    data : dict
        The parsed JSON object ("C", "l", "kappa", "delta_max", "pi_star", "T", "robots": [...]).

    Returns
    -------
    (Problem, list or None)
        The problem and the seed allocation (top task per robot) if the
        instance gives one. Raises InstanceError naming the bad field.
    """
    try:
        return _parse_instance(data)
    except validate.Invalid as exc:
        raise InstanceError(str(exc)) from None


def _parse_instance(data: Any) -> tuple[Problem, list[int] | None]:
    if not isinstance(data, dict):
        raise InstanceError("instance: expected a JSON object")
    known = {"C", "l", "kappa", "delta_max", "switch_cost", "pi_star", "T", "robots", "alpha_seed"}
    known |= {"n_min", "n_max", "requires", "allow_idle"}
    extra = sorted(set(data) - known)
    if extra:
        raise InstanceError(f"{extra[0]}: unknown field (known: {', '.join(sorted(known))})")
    params = Params(
        C=_number(_field(data, "C", ""), "C", lo=0.0, hi=BIG),
        l=_number(_field(data, "l", ""), "l", lo=0.0, hi=BIG),
        kappa=_number(_field(data, "kappa", ""), "kappa", above=1.0, hi=BIG),
        delta_max=_number(_field(data, "delta_max", ""), "delta_max", positive=True, hi=BIG),
        switch_cost=_number(data["switch_cost"], "switch_cost", lo=0.0, hi=BIG) if "switch_cost" in data else 0.0,
    )
    pi_star = _field(data, "pi_star", "")
    if not isinstance(pi_star, list) or not pi_star:
        raise InstanceError("pi_star: expected a non-empty list of numbers (one per task)")
    M = len(pi_star)
    pi_star = _vector(pi_star, "pi_star", M, max_items=MAX_TASKS, lo=-BIG, hi=BIG)
    T = _vector(data["T"], "T", M, lo=0.0, hi=BIG) if "T" in data else [1.0] * M
    robots = _field(data, "robots", "")
    if not isinstance(robots, list) or not robots:
        raise InstanceError("robots: expected a non-empty list of robot objects")
    if len(robots) > MAX_ROBOTS:
        raise InstanceError(f"robots: {len(robots)} robots, at most {MAX_ROBOTS}")
    Lg: list[list[list[float]]] = []
    r: list[list[float]] = []
    s: list[list[float]] = []
    u_max: list[list[float]] = []
    previous: list[int] = []
    for i, rob in enumerate(robots):
        where = f"robots[{i}]"
        if not isinstance(rob, dict):
            raise InstanceError(f"{where}: expected an object")
        extra = sorted(set(rob) - set(ROBOT_FIELDS))
        if extra:
            raise InstanceError(f"{where}.{extra[0]}: unknown field (known: {', '.join(ROBOT_FIELDS)})")
        si = _vector(_field(rob, "s", where + "."), where + ".s", M, nonneg=True)
        bad = [k for k, v in enumerate(si) if v > 1.0]
        if bad:
            raise InstanceError(f"{where}.s[{bad[0]}]: must be in [0, 1], got {si[bad[0]]}")
        rows = _field(rob, "Lg", where + ".")
        if not isinstance(rows, list) or len(rows) != M:
            raise InstanceError(f"{where}.Lg: expected {M} rows of 2 numbers")
        Lg.append([_vector(row, f"{where}.Lg[{m}]", 2, lo=-BIG, hi=BIG) for m, row in enumerate(rows)])
        r.append(_vector(_field(rob, "r", where + "."), where + ".r", M, lo=-BIG, hi=BIG))
        s.append(si)
        u_max.append(_vector(_field(rob, "u_max", where + "."), where + ".u_max", 2, positive=True, hi=BIG))
        previous.append(_task_index(rob.get("previous", -1), where + ".previous", M))
    rows_seed = data.get("alpha_seed")
    seed: list[int] | None = None
    if rows_seed is not None:
        if not isinstance(rows_seed, list) or len(rows_seed) != len(robots):
            raise InstanceError(f"alpha_seed: expected {len(robots)} rows of {M} 0/1 values")
        seed = [_seed_row(row, f"alpha_seed[{i}]", M) for i, row in enumerate(rows_seed)]
    needs = _parse_needs(data, robots, M)
    barrier, allowed = _parse_charge_rows(robots, u_max, M, needs is not None and needs.allow_idle)
    Lg_a, r_a, s_a, u_a, pi_a, T_a = (np.asarray(a, dtype=float) for a in (Lg, r, s, u_max, pi_star, T))
    problem = Problem.build(
        Lg_a,
        r_a,
        s_a,
        u_a,
        pi_a,
        T_a,
        params,
        prev_top=np.asarray(previous),
        needs=needs,
        barrier=barrier,
        allowed=allowed,
        idle_w=_parse_idle_w(robots, u_max, needs is not None and needs.allow_idle),
    )
    return problem, seed


def _parse_idle_w(robots: list[Any], u_max: list[list[float]], idle: bool) -> np.ndarray | None:
    """Per robot "idle_w" ([w_x, w_y] within u_max: its velocity when idle, towards its park, docs/method.md
    sec. 12.3; default the stop) as Problem.idle_w; None when no robot gives one. Only with allow_idle."""
    if not any("idle_w" in rob for rob in robots):
        return None
    w = np.zeros((len(robots), 2))
    for i, rob in enumerate(robots):
        if "idle_w" in rob:
            where = f"robots[{i}].idle_w"
            if not idle:
                raise InstanceError(f"{where}: an idle velocity needs allow_idle")
            w[i] = _vector(rob["idle_w"], where, 2, lo=-BIG, hi=BIG)
            if np.any(np.abs(w[i]) > u_max[i]):
                raise InstanceError(f"{where}: {w[i].tolist()} is beyond u_max {u_max[i]}")
    return w


def _parse_charge_rows(
    robots: list[Any], u_max: list[list[float]], M: int, idle: bool
) -> tuple[np.ndarray | None, np.ndarray | None]:
    """Per robot "barrier" ([Lb_x, Lb_y, rb]: Lb . u >= rb, docs/method.md sec. 13) and "allowed" (M booleans),
    as Problem.barrier (N, 3; rb = -inf: none) and Problem.allowed (N, M); None when no robot gives one. A row no
    input in the box meets, or a robot allowed no task and no idling, is refused naming the robot's field."""
    N = len(robots)
    barrier = np.array([[0.0, 0.0, -np.inf]] * N)
    allowed = np.ones((N, M), dtype=bool)
    for i, rob in enumerate(robots):
        where = f"robots[{i}]."
        if "barrier" in rob:
            row = _vector(rob["barrier"], where + "barrier", 3, lo=-BIG, hi=BIG)
            reach = abs(row[0]) * u_max[i][0] + abs(row[1]) * u_max[i][1]
            if row[2] > reach:
                raise InstanceError(
                    f"{where}barrier: no input within u_max meets it (Lb . u reaches {reach:g} < rb = {row[2]:g})"
                )
            barrier[i] = row
        if "allowed" in rob:
            flags = validate.array(rob["allowed"], where + "allowed", length=M)
            bad = [k for k, v in enumerate(flags) if not isinstance(v, bool)]
            if bad:
                raise InstanceError(f"{where}allowed[{bad[0]}]: expected true or false, got {flags[bad[0]]!r}")
            if not any(flags) and not idle:
                raise InstanceError(f"{where}allowed: no task is allowed and allow_idle is off")
            allowed[i] = flags
    has_row = any("barrier" in rob for rob in robots)
    return (barrier if has_row else None), (allowed if any("allowed" in rob for rob in robots) else None)


def _parse_needs(data: dict[str, Any], robots: list[Any], M: int) -> Needs | None:
    """The needs fields (docs/method.md sec. 12), checked to be meetable: else the error names the task."""
    keys = ("n_min", "n_max", "requires", "allow_idle")
    if not any(k in data for k in keys) and not any("capabilities" in rob for rob in robots):
        return None
    counts: dict[str, list[int]] = {}
    for key in ("n_min", "n_max"):
        if key in data:
            counts[key] = [int(v) for v in validate.vector(data[key], key, M, integer=True, lo=0, hi=MAX_ROBOTS)]
    requires = data.get("requires", [{}] * M)
    if not isinstance(requires, list) or len(requires) != M:
        raise InstanceError(f"requires: expected {M} tables of feature: number (one per task)")
    reqs = [feature_map(table, f"requires[{m}]") for m, table in enumerate(requires)]
    caps = [feature_map(rob.get("capabilities", {}), f"robots[{i}].capabilities") for i, rob in enumerate(robots)]
    idle = data.get("allow_idle", False)
    if not isinstance(idle, bool):
        raise InstanceError(f"allow_idle: expected true or false, got {idle!r}")
    needs = needs_from_maps(caps, reqs, counts.get("n_min"), counts.get("n_max"), idle)
    reason = check_needs(needs)
    if reason:
        raise InstanceError(reason)
    return needs


def _task_index(value: Any, where: str, M: int) -> int:
    """A robot's previous top task: an integer in [0, M), or -1 for none."""
    if isinstance(value, bool) or not isinstance(value, int) or not -1 <= value < M:
        raise InstanceError(f"{where}: expected a task index in 0..{M - 1} or -1 (none), got {value!r}")
    return value


def _seed_row(row: Any, where: str, M: int) -> int:
    if not isinstance(row, list) or len(row) != M or any(v not in (0, 1) for v in row) or sum(row) != 1:
        raise InstanceError(f"{where}: expected {M} values of 0/1 with exactly one 1")
    return row.index(1)


def solution_json(sol: Solution, n_tasks: int) -> dict[str, Any]:
    """The solution contract of docs/method.md sec. 10, plus bound, gap and search statistics."""
    out: dict[str, Any] = {
        "status": sol.status,
        "objective": None if not math.isfinite(sol.objective) else sol.objective,
        "alpha": sol.alpha(n_tasks).tolist(),
        "u": np.asarray(sol.u).tolist(),
        "delta": np.asarray(sol.delta).tolist(),
        "bound": None if not math.isfinite(sol.bound) else sol.bound,
        "stats": {k: (float(v) if isinstance(v, (np.floating, float)) else v) for k, v in sol.stats.items()},
    }
    if sol.reason:
        out["reason"] = sol.reason
    if sol.infeasible_robots:
        out["infeasible_robots"] = sol.infeasible_robots
        out["fallback"] = (
            "robots listed in infeasible_robots cannot meet their rows for any top task "
            "even at delta_max: they get u = 0 and no task; the others are the optimum "
            "of the remaining problem"
        )
    return out


def solve_instance(data: dict[str, Any]) -> dict[str, Any]:
    """The Python twin of `mrta solve`: an instance dict in, the solution dict out.

    Parameters
    ----------
    data : dict
        An instance in the JSON contract (docs/method.md sec. 10).

    Returns
    -------
    dict
        {"status", "objective", "alpha" (N lists of M 0/1), "u" (N lists of 2,
        m/s), "delta" (N lists of M), plus timings and counts}. Raises
        InstanceError (naming the field) on a malformed instance.
    """
    problem, seed = parse_instance(data)
    return solution_json(solve(problem, seed_top=seed), problem.n_tasks)
