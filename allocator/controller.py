"""One step of the paper's Algorithm 1 for whatever team is present: rows, MIQP, commands, specializations.

Transport-free and clock-free: the embedded run and the distributed allocator
process both drive this class. Robots are keyed by id, so the team may change
between steps (a robot that vanishes is forgotten; one that joins starts from
its initial specialization).

The caller's cycle per control step:
    decision = allocator.step(ids, models, states, psis, t)  # psis None in baseline mode; t the step's time
    u_safe = <safety filter>(decision.u)                   # always last, as on the Robotarium
    allocator.commit(ids, u_safe)                          # what the robots were really given
The specialization update for step k happens at the start of step k+1, when
the states it needs (x_act[k+1]) are known.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from allocator.miqp import solve
from allocator.problem import Params, Problem
from allocator.rows import Gamma, robot_rows
from allocator.specialization import progress_gap, update_specialization
from allocator.tasks import TaskSet, as_task_set

MODES = ("robust", "baseline")


@dataclass(frozen=True)
class TeamConfig:
    """The team's tasks and the method's parameters.

    tasks: a TaskSet, or anything `allocator.tasks.as_task_set` takes (a sequence
    of tasks of any kinds, or go-to-goal goals (M, 2), named t1 ... tM).
    """

    tasks: TaskSet
    pi_star: np.ndarray  # (M,)
    T: np.ndarray  # (M,)
    params: Params
    gamma: Gamma
    beta: float
    dt: float
    mode: str = "robust"

    def __post_init__(self):
        if self.mode not in MODES:
            raise ValueError(f"mode must be one of {MODES}, not {self.mode!r}")
        object.__setattr__(self, "tasks", as_task_set(self.tasks))

    @property
    def task_ids(self) -> tuple:
        return self.tasks.ids


@dataclass
class _Memory:
    s: np.ndarray
    top: int = -1
    x: np.ndarray | None = None
    u: np.ndarray | None = None
    psi: np.ndarray | None = None


@dataclass
class Decision:
    ids: list
    top: np.ndarray  # (N,) task index, -1 for none
    w: np.ndarray  # (N, 2) output-point velocities from the MIQP
    u: np.ndarray  # (N, 2) the same as native inputs, before the safety filter
    s: np.ndarray  # (N, M) the specializations this step's MIQP used
    status: str
    objective: float
    solve_time: float
    stats: dict = field(default_factory=dict)


class AdaptiveAllocator:
    def __init__(self, config: TeamConfig, initial_s: dict):
        self.config = config
        self.initial_s = {k: np.asarray(v, dtype=float) for k, v in initial_s.items()}
        self.memory: dict[str, _Memory] = {}
        self.events = {"solver_errors": 0, "infeasible_steps": 0, "nonfinite_commands": 0}

    def specializations(self, ids) -> np.ndarray:
        return np.array([self._memory(i).s for i in ids])

    def _memory(self, rid: str) -> _Memory:
        if rid not in self.memory:
            M = len(self.config.task_ids)
            self.memory[rid] = _Memory(s=self.initial_s.get(rid, np.ones(M)).copy())
        return self.memory[rid]

    def _update_specializations(self, ids, models, states, t) -> None:
        cfg = self.config
        for rid, model, x in zip(ids, models, states):
            mem = self._memory(rid)
            if mem.x is None or mem.u is None or mem.top < 0:
                continue
            psi = mem.psi if cfg.mode == "robust" else None
            dh = progress_gap(model, mem.x, mem.u, x, cfg.tasks, cfg.dt, psi, t)
            alpha = np.zeros(len(cfg.task_ids))
            alpha[mem.top] = 1.0
            mem.s = update_specialization(mem.s, alpha, dh, cfg.beta)

    def step(self, ids, models, states, psis=None, t: float | None = None) -> Decision:
        """One step at time t (s): the specialization update for the previous step, rows, MIQP, inputs.

        psis: per robot the (p, n) Psi vertices or None (ignored in baseline mode);
        t: the time of `states`, needed when a task moves (its goal is evaluated at t).
        """
        cfg = self.config
        ids = list(ids)
        for gone in set(self.memory) - set(ids):
            del self.memory[gone]
        self._update_specializations(ids, models, states, t)
        if cfg.mode == "baseline" or psis is None:
            psis = [None] * len(ids)
        rows = [robot_rows(m, x, cfg.tasks, cfg.gamma, p, t) for m, x, p in zip(models, states, psis)]
        s = self.specializations(ids)
        # The remembered tops are both the search's seed and, for params.switch_cost,
        # the previous allocation (-1 for a robot that just joined or had no task).
        seed = [self._memory(i).top for i in ids]
        problem = Problem.build(np.array([r[0] for r in rows]), np.array([r[1] for r in rows]), s,
                                np.array([[m.output_speed_limit] * 2 for m in models]), cfg.pi_star, cfg.T,
                                cfg.params, prev_top=seed)
        t0 = time.perf_counter()
        try:
            sol = solve(problem, seed_top=seed if min(seed) >= 0 else None)
            top, w, status, objective, stats = sol.top, sol.u, sol.status, sol.objective, sol.stats
        except Exception as exc:  # noqa: BLE001 - a solver failure must never stop the robots' loop
            self.events["solver_errors"] += 1
            top, w = np.array(seed), np.zeros((len(ids), 2))
            status, objective, stats = f"error: {type(exc).__name__}", float("nan"), {}
        solve_time = time.perf_counter() - t0
        if status == "infeasible":
            self.events["infeasible_steps"] += 1
        u = np.array([m.input_from_output_velocity(x, wi) for m, x, wi in zip(models, states, w)])
        bad = ~np.all(np.isfinite(u), axis=1)
        if np.any(bad):  # never a NaN to a robot: stop it instead
            self.events["nonfinite_commands"] += int(bad.sum())
            u[bad] = 0.0
            w = np.where(bad[:, None], 0.0, w)
        for rid, x, psi, m in zip(ids, states, psis, top):
            mem = self._memory(rid)
            mem.x, mem.psi, mem.top, mem.u = np.array(x, dtype=float), psi, int(m), None
        return Decision(ids, np.asarray(top), w, u, s, status, objective, solve_time, stats)

    def commit(self, ids, u_applied) -> None:
        """Record the inputs actually applied (after the safety filter) for the next update."""
        for rid, u in zip(ids, u_applied):
            self._memory(rid).u = np.array(u, dtype=float)
