"""One step of the paper's Algorithm 1 for whatever team is present: rows, MIQP, commands, specializations.

Transport-free and clock-free: the embedded run and the distributed allocator
process both drive this class, and so can a user's own simulation loop. Robots
are keyed by id, so the team may change between steps (a robot that vanishes
is forgotten; one that joins starts from its initial specialization).

The caller's cycle per control step:
    decision = allocator.step(ids, models, states, psis, t)  # psis None in baseline mode; t the step's time
    u_safe = <safety filter>(decision.u)                   # always last, as on the Robotarium
    allocator.commit(ids, u_safe)                          # what the robots were really given
The specialization update for step k happens at the start of step k+1, when
the states it needs (x_act[k+1]) are known. `step_poses` is the same cycle in
one call for a simulator that keeps the team in columns (the Robotarium's rps).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike

from mrta.allocator.miqp import solve, warm_up
from mrta.allocator.problem import Params, Problem
from mrta.allocator.rows import Gamma, TeamTerms, robot_terms, team_pushes, team_rows
from mrta.allocator.specialization import BETA, progress_gaps, update_specialization
from mrta.allocator.tasks import TaskSet, as_task_set, go_to_goal_tasks
from mrta.sim.columns import inputs_from_columns, states_from_poses, team_models
from mrta.sim.kinds import RobotModel
from mrta.sim.robotarium import DT

MODES = ("robust", "baseline")


def _float_array(value, shape: tuple, name: str) -> np.ndarray:
    a = np.array(value, dtype=float)
    if a.shape != shape or not np.all(np.isfinite(a)):
        raise ValueError(f"{name} must be a finite array of shape {shape}, got {np.shape(value)}")
    return a


def _check_states(ids: list, models: Sequence[RobotModel], states: Sequence) -> None:
    """One state per robot, of its model's length, finite: a NaN or inf state gave rows the search never
    finished on (PIQP warning at every pair), so it is refused here, naming the robot."""
    if not len(ids) == len(models) == len(states):
        raise ValueError(
            f"ids, models and states must have one entry per robot, got {len(ids)}, {len(models)}, {len(states)}"
        )
    for rid, m, x in zip(ids, models, states):
        if np.ndim(x) != 1 or len(x) != m.n_state or not all(map(math.isfinite, x)):
            raise ValueError(
                f"states[{rid!r}] must be {m.n_state} finite numbers ({type(m).__name__}), got shape {np.shape(x)}"
            )


@dataclass(frozen=True)
class TeamConfig:
    """The tasks and the method's constants: everything the allocator needs besides the robots.

    Every constant defaults to the value the shipped scenarios use (one home:
    `Params`, `Gamma`, `mrta.allocator.specialization.BETA`, `mrta.sim.robotarium.DT`).
    `TeamConfig.go_to_goal(goals)` builds one from goal points alone.

    Attributes
    ----------
    tasks : TaskSet
        The M tasks, of any kinds in `mrta.allocator.tasks.TASK_KINDS` (go-to-goal,
        track, ...); anything `mrta.allocator.tasks.as_task_set` takes is accepted:
        a TaskSet, a sequence of tasks, or go-to-goal goals (M, 2) in m.
        `task_ids` are their names (allocations, trace columns ``s_<task id>``).
    pi_star : ndarray, shape (M,)
        Desired fraction of the team on each task, >= 0 (usually summing to 1).
    T : ndarray, shape (M,), optional
        Weight of each task in the distribution term, >= 0; default all 1.
    params : Params
        MIQP constants C, l, kappa, delta_max.
    gamma : Gamma
        Class-K function of the task rows; default linear, gain 0.08 1/s.
    beta : float
        Specialization update rate beta_1, 1/m^2, >= 0; default 1.
    dt : float
        Control period, s: the time between two `step` calls (the
        specialization law compares one step's progress with the model's);
        default 0.033, the Robotarium's.
    mode : str
        ``"robust"`` (rows and updates use the Psi hulls passed to `step`) or
        ``"baseline"`` (the nominal model, Psi ignored).
    """

    tasks: TaskSet
    pi_star: np.ndarray
    T: np.ndarray | None = None
    params: Params = field(default_factory=Params)
    gamma: Gamma = field(default_factory=Gamma)
    beta: float = BETA
    dt: float = DT
    mode: str = "robust"

    def __post_init__(self):
        if self.mode not in MODES:
            raise ValueError(f"mode must be one of {MODES}, not {self.mode!r}")
        tasks = as_task_set(self.tasks)
        M = len(tasks)
        if M == 0:
            raise ValueError("tasks: at least one task is needed")
        pi_star = _float_array(self.pi_star, (M,), "pi_star")
        T = np.ones(M) if self.T is None else _float_array(self.T, (M,), "T")
        if np.any(pi_star < 0) or np.any(T < 0):
            raise ValueError("pi_star and T must be >= 0")
        if not (np.isfinite(self.beta) and self.beta >= 0):
            raise ValueError(f"beta must be finite and >= 0, got {self.beta!r}")
        if not (np.isfinite(self.dt) and self.dt > 0):
            raise ValueError(f"dt must be a positive number of seconds, got {self.dt!r}")
        for name, value in (("tasks", tasks), ("pi_star", pi_star), ("T", T)):
            object.__setattr__(self, name, value)

    @classmethod
    def go_to_goal(
        cls,
        goals: ArrayLike,
        pi_star: ArrayLike | None = None,
        *,
        task_ids: Sequence[str] | None = None,
        T: ArrayLike | None = None,
        **constants,
    ) -> TeamConfig:
        """A team whose tasks are "bring a robot's output point to this goal".

        Parameters
        ----------
        goals : array_like, shape (M, 2)
            Goal points, m (the Robotarium arena is [-1.6, 1.6] x [-1, 1]).
        pi_star : array_like, shape (M,), optional
            Desired fraction of the team per task; default 1/M each.
        task_ids : sequence of str, optional
            Task names; default ``"t1"``, ``"t2"``, ...
        T : array_like, shape (M,), optional
            Task weights in the distribution term; default all 1.
        **constants
            Any other field: params, gamma, beta, dt, mode (defaults as in the class).

        Returns
        -------
        TeamConfig
        """
        goals = np.asarray(goals, dtype=float)
        if goals.ndim != 2 or goals.shape[1] != 2:
            raise ValueError(f"goals must have shape (M, 2) (x, y in m), got {goals.shape}")
        M = len(goals)
        return cls(
            tasks=TaskSet(go_to_goal_tasks(goals, task_ids)),
            pi_star=np.full(M, 1.0 / max(M, 1)) if pi_star is None else pi_star,
            T=T,
            **constants,
        )

    @property
    def task_ids(self) -> tuple:
        """The tasks' names, in order (index m = column m of every row)."""
        return self.tasks.ids

    @property
    def n_tasks(self) -> int:
        """M, the number of tasks."""
        return len(self.task_ids)


@dataclass
class _Memory:
    s: np.ndarray
    top: int = -1
    x: np.ndarray | None = None
    u: np.ndarray | None = None
    psi: np.ndarray | None = None
    terms: tuple | None = None  # mrta.allocator.rows.robot_terms at x: the next update's predictions start there
    push: np.ndarray | None = (
        None  # psi's vertices as pushes on the output point at x (mrta.allocator.rows.team_pushes)
    )


@dataclass
class Decision:
    """One step's answer of the allocator, before the safety filter.

    Attributes
    ----------
    ids : list of str
        The robots, in the order of every array below (N).
    top : ndarray of int, shape (N,)
        Index into `TeamConfig.task_ids` of each robot's allocated task, -1 for none.
    w : ndarray, shape (N, 2)
        The MIQP's output-point velocities, m/s.
    u : ndarray, shape (N, 2)
        The same as each body's native input ([v, omega] in m/s, rad/s for a
        unicycle, [vx, vy] in m/s for a single integrator), before the safety filter.
    s : ndarray, shape (N, M)
        The specializations this step's MIQP used, in [0, 1].
    status : str
        The solver's status: ``"optimal"``, ``"infeasible"`` or ``"error: ..."``
        (then w = u = 0 and the previous allocation is kept).
    objective : float
        The MIQP's optimal value (nan on a solver error).
    solve_time : float
        Wall time of the MIQP solve, s.
    stats : dict
        Solver statistics (QP solves, bound rounds).
    points : ndarray, shape (N, 2), optional
        The robots' output points at the step's states, m.
    h : ndarray, shape (N, M), optional
        Every task's h = -V at those points and the step's time (the trace's energy is -h of the held task).
    """

    ids: list
    top: np.ndarray
    w: np.ndarray
    u: np.ndarray
    s: np.ndarray
    status: str
    objective: float
    solve_time: float
    stats: dict = field(default_factory=dict)
    points: np.ndarray | None = None
    h: np.ndarray | None = None

    def tasks(self, task_ids: Sequence[str]) -> dict:
        """{robot id: allocated task id, or None}, task ids from `TeamConfig.task_ids`."""
        return {rid: (task_ids[m] if m >= 0 else None) for rid, m in zip(self.ids, self.top)}


class AdaptiveAllocator:
    """The paper's adaptive allocator (Algorithm 1) for a team that may change between steps.

    Parameters
    ----------
    config : TeamConfig
        The tasks and constants (`TeamConfig.go_to_goal(goals)` for goal points).
    initial_s : mapping of str to array_like (M,), optional
        Initial specialization of robots by id, in [0, 1]; robots not named
        (and all robots, by default) start at 1 for every task.

    Attributes
    ----------
    memory : dict
        Per robot id: current specialization s (M,), last allocated task, and
        the state, input and Psi of the last step (for the next update).
    events : dict
        Counts of solver errors, infeasible steps and non-finite commands (zeroed).
    last_decision : Decision or None
        The most recent `step`'s answer.
    """

    def __init__(self, config: TeamConfig, initial_s: Mapping[str, Sequence[float]] | None = None):
        self.config = config
        M = config.n_tasks
        self.initial_s = {}
        for rid, v in (initial_s or {}).items():
            s0 = _float_array(v, (M,), f"initial_s[{rid!r}]")
            if np.any(s0 < 0) or np.any(s0 > 1):
                raise ValueError(f"initial_s[{rid!r}]: every specialization must be in [0, 1]")
            self.initial_s[rid] = s0
        self.memory: dict[str, _Memory] = {}
        self.events = {"solver_errors": 0, "infeasible_steps": 0, "nonfinite_commands": 0}
        self.last_decision: Decision | None = None
        warm_up()  # the compiled kernels loaded now, not in the first step

    def specializations(self, ids: Sequence[str]) -> np.ndarray:
        """Current specializations of robots `ids`, shape (N, M), in [0, 1]."""
        return np.array([self._memory(i).s for i in ids])

    def allocation(self) -> dict:
        """{robot id: the task id it holds, or None}, as of the last step."""
        tids = self.config.task_ids
        return {rid: (tids[m.top] if m.top >= 0 else None) for rid, m in self.memory.items()}

    def _memory(self, rid: str) -> _Memory:
        if rid not in self.memory:
            M = len(self.config.task_ids)
            self.memory[rid] = _Memory(s=self.initial_s.get(rid, np.ones(M)).copy())
        return self.memory[rid]

    def _update_specializations(self, ids, models, t, h_now) -> None:
        cfg = self.config
        idx = [
            i for i, rid in enumerate(ids) if (m := self._memory(rid)).x is not None and m.u is not None and m.top >= 0
        ]
        if not idx:
            return
        mems = [self._memory(ids[i]) for i in idx]
        psis = [m.psi for m in mems] if cfg.mode == "robust" else None
        dh = progress_gaps(
            [models[i] for i in idx],
            [m.x for m in mems],
            [m.u for m in mems],
            h_now[idx],
            cfg.tasks,
            cfg.dt,
            psis,
            t,
            terms_prev=TeamTerms([m.terms for m in mems]),
            pushes_prev=[m.push for m in mems],
        )
        alpha = np.zeros(dh.shape)
        alpha[np.arange(len(idx)), [m.top for m in mems]] = 1.0
        for m, s in zip(mems, update_specialization(np.array([m.s for m in mems]), alpha, dh, cfg.beta)):
            m.s = s

    def step(
        self,
        ids: Sequence[str],
        models: Sequence[RobotModel],
        states: Sequence[np.ndarray],
        psis: Sequence[np.ndarray | None] | None = None,
        t: float | None = None,
    ) -> Decision:
        """One control step at time t: update the specializations, solve the MIQP, map to native inputs.

        Parameters
        ----------
        ids : sequence of str, length N
            The robots present now; robots seen before and missing now are forgotten.
        models : sequence of RobotModel, length N
            Each robot's nominal model (`sim.Unicycle`, `sim.SingleIntegrator`).
        states : sequence of ndarray
            Each robot's state, shape (model.n_state,): [x, y, theta] (m, m, rad)
            for a unicycle, [x, y] (m) for a single integrator.
        psis : sequence of (ndarray of shape (p, n_state) or None), optional
            Robust mode: each robot's learned disturbance hull vertices Psi(x)
            in state units per second (`DisturbanceGP.psi`, `OnlineLearner.psi`);
            None for a robot without a model. Ignored in baseline mode.
        t : float, optional
            The time of `states`, s; needed when a task moves (its goal is
            evaluated at t), ignored otherwise.

        Returns
        -------
        Decision
            The allocation and the nominal inputs `u` (N, 2). Apply a safety
            filter to `u`, then call `commit` with what the robots were given.
            Never raises on a solver failure: status ``"error: ..."`` and zero inputs.
        """
        cfg = self.config
        ids = list(ids)
        _check_states(ids, models, states)
        for gone in set(self.memory) - set(ids):
            del self.memory[gone]
        robots = [robot_terms(m, x) for m, x in zip(models, states)]  # once per step: rows, trace, next update
        terms = TeamTerms(robots)
        values = cfg.tasks.values(terms.points, t)  # h at this step's states: rows and the update
        self._update_specializations(ids, models, t, values[0])
        if cfg.mode == "baseline" or psis is None:
            psis = [None] * len(ids)
        pushes = team_pushes(models, states, psis)
        Lg, r = team_rows(models, states, cfg.tasks, cfg.gamma, psis, t, values=values, terms=terms, pushes=pushes)
        s = self.specializations(ids)
        # The remembered tops are both the search's seed and, for params.switch_cost,
        # the previous allocation (-1 for a robot that just joined or had no task).
        seed = [self._memory(i).top for i in ids]
        problem = Problem.build(
            Lg,
            r,
            s,
            np.array([[m.output_speed_limit] * 2 for m in models]),
            cfg.pi_star,
            cfg.T,
            cfg.params,
            prev_top=seed,
        )
        t0 = time.perf_counter()
        try:
            sol = solve(problem, seed_top=seed if min(seed) >= 0 else None)
            top, w, status, objective, stats = sol.top, sol.u, sol.status, sol.objective, sol.stats
        except Exception as exc:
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
        for rid, rt, psi, push, m in zip(ids, robots, psis, pushes, np.asarray(top).tolist()):
            mem = self._memory(rid)
            mem.x, mem.psi, mem.top, mem.u, mem.terms, mem.push = np.array(rt[0]), psi, int(m), None, rt, push
        self.last_decision = Decision(
            ids, np.asarray(top), w, u, s, status, objective, solve_time, stats, terms.points, values[0]
        )
        return self.last_decision

    def commit(self, ids: Sequence[str], u_applied: ArrayLike) -> None:
        """Record the inputs actually applied (after the safety filter) for the next update.

        Parameters
        ----------
        ids : sequence of str, length N
            The robots of the last `step`.
        u_applied : array_like, shape (N, 2)
            Their inputs as applied, native units. A robot without a committed
            input is skipped by the next specialization update.
        """
        for rid, u in zip(ids, u_applied):
            self._memory(rid).u = np.array(u, dtype=float)

    def step_poses(
        self,
        poses: ArrayLike,
        models: RobotModel | Sequence[RobotModel],
        psis: Sequence[np.ndarray | None] | None = None,
        safety: Callable[[np.ndarray, np.ndarray], np.ndarray] | None = None,
        ids: Sequence[str] | None = None,
        t: float | None = None,
    ) -> np.ndarray:
        """`step`, safety filter and `commit` in one call, on column arrays (the Robotarium's rps).

        Parameters
        ----------
        poses : array_like, shape (3, N)
            Column i is robot i's [x; y; theta] (m, m, rad), as rps's
            `get_poses()`; (2, N) if no robot is a unicycle.
        models : RobotModel or sequence of RobotModel
            A model for every column, or one model for the whole team.
        psis : sequence of (ndarray (p, n_state) or None), optional
            Robust mode: the Psi hull vertices per robot (see `step`).
        safety : callable, optional
            ``safety(inputs (2, N), poses (3, N)) -> inputs (2, N)``, applied last:
            `sim.pose_filter(sim.safety_filter(), models)`, or an rps barrier
            certificate. None: the nominal inputs are applied as they are.
        ids : sequence of str, optional
            Robot ids of the columns; default ``"0"``, ``"1"``, ...
        t : float, optional
            The time of `poses`, s (needed when a task moves, see `step`).

        Returns
        -------
        ndarray, shape (2, N)
            The inputs to apply, after `safety`: [v; omega] (m/s, rad/s) for a
            unicycle, [vx; vy] (m/s) for a single integrator. They are committed,
            so apply exactly these. The allocation is in `last_decision` and
            `allocation()`.
        """
        poses = np.asarray(poses, dtype=float)
        states = states_from_poses(models, poses)
        n = len(states)
        ids = [str(i) for i in range(n)] if ids is None else [str(i) for i in ids]
        if len(ids) != n:
            raise ValueError(f"{len(ids)} ids for {n} pose columns")
        decision = self.step(ids, team_models(models, n), states, psis, t)
        inputs = decision.u.T.copy()
        if safety is not None:
            inputs = inputs_from_columns(safety(inputs, poses), n).T.copy()
            bad = ~np.all(np.isfinite(inputs), axis=0)
            if np.any(bad):  # a foreign certificate's NaN never reaches a robot either
                self.events["nonfinite_commands"] += int(bad.sum())
                inputs[:, bad] = 0.0
        self.commit(ids, inputs.T)
        return inputs
