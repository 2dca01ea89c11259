"""The MIQP of one allocator step: the problem from the team's rows, the solve with its safe fallback, and
the native inputs, never a NaN to a robot. Pure of the allocator's memory (the controller passes what they
need), so the step's cycle in mrta.allocator.controller reads as the paper's Algorithm 1."""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import ArrayLike

from mrta.allocator.battery import TeamBatteries
from mrta.allocator.miqp import solve
from mrta.allocator.mission import TaskSpec
from mrta.allocator.needs import needs_from_maps
from mrta.allocator.pair_batch import PairCache
from mrta.allocator.problem import Needs, Problem
from mrta.allocator.team_config import TeamConfig
from mrta.sim.kinds import RobotModel
from mrta.sim.team_maps import groups


class Solved(NamedTuple):
    """One step's MIQP answer: each robot's top task (-1: none), output velocities (N, 2) and the solver's report."""

    top: np.ndarray
    w: np.ndarray
    status: str
    objective: float
    solve_time: float
    stats: dict[str, Any]


def check_states(ids: Sequence[str], models: Sequence[RobotModel], states: Sequence[ArrayLike]) -> None:
    """One state per robot, of its model's length, finite: a NaN or inf state gave rows the search never
    finished on (PIQP warning at every pair), so it is refused here, naming the robot."""
    if not len(ids) == len(models) == len(states):
        raise ValueError(
            f"ids, models and states must have one entry per robot, got {len(ids)}, {len(models)}, {len(states)}"
        )
    suspects: list[int] = []
    for g in groups(models):  # every robot of a kind at once; robot by robot only where that is not clean
        try:
            X = np.array([states[i] for i in g.idx.tolist()], dtype=float)
            if X.shape == (len(g.idx), g.model.n_state) and np.isfinite(X).all():
                continue
        except (ValueError, TypeError):
            pass
        suspects.extend(g.idx.tolist())
    for i in sorted(suspects):
        rid, m, x = ids[i], models[i], states[i]
        v = np.asarray(x)
        if v.ndim != 1 or len(v) != m.n_state or not all(map(math.isfinite, v.tolist())):
            raise ValueError(
                f"states[{rid!r}] must be {m.n_state} finite numbers ({type(m).__name__}), got shape {np.shape(x)}"
            )


def idle_solution(n: int) -> Solved:
    """Every task done: nobody holds a task and the team stands still until one is added."""
    return Solved(np.full(n, -1), np.zeros((n, 2)), "no_task", float("nan"), 0.0, {})


def safe_inputs(
    models: Sequence[RobotModel], states: Sequence[np.ndarray], w: np.ndarray, events: dict[str, int]
) -> tuple[np.ndarray, np.ndarray]:
    """(native inputs u, output velocities w) for the MIQP's w; never a NaN to a robot: it is stopped instead."""
    u = inputs_from_output_velocities(models, states, w)
    bad = ~np.all(np.isfinite(u), axis=1)
    if np.any(bad):
        events["nonfinite_commands"] += int(bad.sum())
        u[bad] = 0.0
        w = np.where(bad[:, None], 0.0, w)
    return u, w


def inputs_from_output_velocities(
    models: Sequence[RobotModel], states: Sequence[np.ndarray], w: np.ndarray
) -> np.ndarray:
    """(N, 2): input_from_output_velocity of every robot, all robots of a kind at once where the kind has
    batch_input_from_output_velocity (the same numpy operations over arrays)."""
    n = len(models)
    u = np.empty((n, 2))
    w = np.asarray(w, dtype=float).reshape(n, 2)
    for g in groups(models):
        if hasattr(g.model, "batch_input_from_output_velocity"):
            X = np.array([states[i] for i in g.idx.tolist()], dtype=float).reshape(len(g.idx), g.model.n_state)
            u[g.idx] = g.model.batch_input_from_output_velocity(X, w[g.idx])
        else:
            for i in g.idx.tolist():
                u[i] = g.model.input_from_output_velocity(states[i], w[i])
    return u


def team_needs(
    cfg: TeamConfig, active: Sequence[TaskSpec], ids: Sequence[str], kinds: Sequence[str | None]
) -> Needs | None:
    """The active tasks' head counts and requirements, the robots' capabilities (docs/method.md sec. 12)."""
    specs = {spec.id: spec for spec in active}
    tasks = [specs[tid] for tid in cfg.task_ids if tid in specs]
    if len(tasks) != cfg.n_tasks or not (
        cfg.allow_idle or cfg.capabilities or any(t.n_min or t.n_max >= 0 or t.requires for t in tasks)
    ):
        return None
    N = len(ids)
    return needs_from_maps(
        [cfg.capability(rid, kind) for rid, kind in zip(ids, kinds)],
        [dict(t.requires) for t in tasks],
        [t.n_min for t in tasks],
        [t.n_max if t.n_max >= 0 else N for t in tasks],
        cfg.allow_idle,
        names=tuple(cfg.task_ids),
    )


def solve_team(
    cfg: TeamConfig,
    Lg: np.ndarray,
    r: np.ndarray,
    s: np.ndarray,
    models: Sequence[RobotModel],
    seed: list[int],
    needs: Needs | None,
    power: TeamBatteries | None,
    cache: PairCache,
    events: dict[str, int],
    idle_w: np.ndarray | None = None,
) -> Solved:
    """The step's MIQP (idle_w: the idle robots' park drives, `mrta.allocator.park`); a solver error keeps the
    seed with w = 0 (counted in events["solver_errors"])."""
    # The remembered tops are both the search's seed and, for params.switch_cost,
    # the previous allocation (-1 for a robot that just joined or had no task).
    problem = Problem.build(
        Lg,
        r,
        s,
        np.array([[m.output_speed_limit] * 2 for m in models]),
        cfg.pi_star,
        cfg.T,
        cfg.params,
        prev_top=np.array(seed, dtype=int),
        needs=needs,
        barrier=power.barrier if power is not None else None,
        allowed=power.allowed if power is not None else None,
        idle_w=idle_w,
    )
    t0 = time.perf_counter()
    try:
        seed_top = seed if min(seed) >= 0 or cfg.allow_idle else None
        sol = solve(problem, seed_top=seed_top, cache=cache)
        stats: dict[str, Any] = sol.stats
        if sol.reason:
            stats["reason"] = sol.reason
        return Solved(sol.top, sol.u, sol.status, sol.objective, time.perf_counter() - t0, stats)
    except Exception as exc:
        events["solver_errors"] += 1
        top, w = np.array(seed), np.zeros((len(seed), 2))
        return Solved(top, w, f"error: {type(exc).__name__}", float("nan"), time.perf_counter() - t0, {})
