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

from collections.abc import Callable, Mapping, Sequence

import numpy as np
from numpy.typing import ArrayLike

from mrta.allocator.battery import Persistence
from mrta.allocator.decision import Decision
from mrta.allocator.lifecycle import RobotMemory, TaskInfo, TaskLifecycle
from mrta.allocator.miqp import warm_up
from mrta.allocator.mission import Mission, TaskSpec, with_weights
from mrta.allocator.pair_batch import PairCache
from mrta.allocator.park import team_idle_w
from mrta.allocator.rows import TeamTerms, team_pushes, team_rows, team_terms
from mrta.allocator.specialization import progress_gaps, update_specialization
from mrta.allocator.tasks.go_to_goal import GoToGoal
from mrta.allocator.team_config import MODES, TeamConfig, _float_array
from mrta.allocator.team_solve import check_states, idle_solution, safe_inputs, solve_team, team_needs
from mrta.sim.battery import Battery
from mrta.sim.columns import inputs_from_columns, states_from_poses, team_models
from mrta.sim.kinds import RobotModel

__all__ = ["MODES", "AdaptiveAllocator", "TaskInfo", "TeamConfig"]


class AdaptiveAllocator(TaskLifecycle):
    """The paper's adaptive allocator (Algorithm 1) for a team that may change between steps.

    Parameters
    ----------
    config : TeamConfig
        The tasks and constants (`TeamConfig.go_to_goal(goals)` for goal points).
    initial_s : mapping of str to array_like (M,), optional
        Initial specialization of robots by id, in [0, 1]; robots not named
        (and all robots, by default) start at 1 for every task.
    specs : sequence of mrta.allocator.mission.TaskSpec, optional
        The tasks with their completion rules and default specializations
        (a scenario's); default: `config`'s tasks and weights, no rules.
    batteries : mapping of str to mrta.sim.battery.Battery, optional
        The robots with a battery, by id, and by kind for robots not named (one joining the team): the
        persistification barrier (docs/method.md sec. 13).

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

    def __init__(
        self,
        config: TeamConfig,
        initial_s: Mapping[str, Sequence[float]] | None = None,
        *,
        specs: Sequence[TaskSpec] | None = None,
        batteries: Mapping[str, Battery] | None = None,
    ):
        self.power = Persistence(batteries or {})  # the batteries' barrier and charging (sec. 13)
        M = config.n_tasks
        self.initial_s: dict[str, dict[str, float]] = {}  # rid -> {task id: s}
        for rid, v in (initial_s or {}).items():
            s0 = _float_array(v, (M,), f"initial_s[{rid!r}]")
            if np.any(s0 < 0) or np.any(s0 > 1):
                raise ValueError(f"initial_s[{rid!r}]: every specialization must be in [0, 1]")
            self.initial_s[rid] = dict(zip(config.task_ids, s0.tolist()))
        if specs is None:  # the config's tasks, without completion rules
            Ts = config.T if config.T is not None else np.ones(M)  # TeamConfig fills it in: never None here
            specs = [
                TaskSpec(
                    task, float(p), float(T), table={"goal": list(task.goal)} if isinstance(task, GoToGoal) else {}
                )
                for task, p, T in zip(config.tasks, config.pi_star, Ts)
            ]
        self.mission = Mission(specs)
        self.config = with_weights(config, self.mission)
        self.idle = False  # every task done: the robots are stopped until a task is added
        self.memory: dict[str, RobotMemory] = {}
        self.events = {"solver_errors": 0, "infeasible_steps": 0, "nonfinite_commands": 0}
        self.pair_cache = PairCache()  # the pairs' multipliers, step to step: speed only (mrta.allocator.pair_batch)
        self.last_decision: Decision | None = None
        self._t: float | None = None  # the last step's time (an operation's time when none is given)
        warm_up()  # the compiled kernels loaded now, not in the first step

    def specializations(self, ids: Sequence[str]) -> np.ndarray:
        """Current specializations of robots `ids`, shape (N, M), in [0, 1]."""
        return np.array([self._memory(i).s for i in ids]).reshape(len(ids), self.config.n_tasks)

    def allocation(self) -> dict[str, str | None]:
        """{robot id: the task id it holds, or None}, as of the last step."""
        tids = self.config.task_ids
        return {rid: (tids[m.top] if m.top >= 0 else None) for rid, m in self.memory.items()}

    def _s0(self, rid: str, kind: str | None, tid: str) -> float:
        own = self.initial_s.get(rid, {})
        return own[tid] if tid in own else self.mission.initial_s(tid, rid, kind)

    def _memory(self, rid: str, kind: str | None = None) -> RobotMemory:
        if rid not in self.memory:
            self.memory[rid] = RobotMemory(
                s=np.array([self._s0(rid, kind, t) for t in self.config.task_ids]), kind=kind
            )
        return self.memory[rid]

    def _update_specializations(
        self, team: Sequence[RobotMemory], models: Sequence[RobotModel], t: float | None, h_now: np.ndarray
    ) -> None:
        """team: the memories of this step's robots, in order."""
        cfg = self.config
        idx = [
            i for i, m in enumerate(team) if m.x is not None and m.u is not None and m.terms is not None and m.top >= 0
        ]
        if not idx:
            return
        mems = [team[i] for i in idx]
        psis = [m.psi for m in mems] if cfg.mode == "robust" else None
        dh = progress_gaps(
            [models[i] for i in idx],
            [m.x for m in mems if m.x is not None],  # all of them (idx): the filters narrow the types
            [m.u for m in mems if m.u is not None],
            h_now[idx],
            cfg.tasks,
            cfg.dt,
            psis,
            t,
            terms_prev=TeamTerms([m.terms for m in mems if m.terms is not None]),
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
        charges: Sequence[float | None] | None = None,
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
        charges : sequence of (float or None), optional
            Each robot's battery charge, J (None: no reading), for the robots in `batteries`.

        Returns
        -------
        Decision
            The allocation and the nominal inputs `u` (N, 2). Apply a safety
            filter to `u`, then call `commit` with what the robots were given.
            Never raises on a solver failure: status ``"error: ..."`` and zero inputs.
        """
        cfg = self.config
        ids = list(ids)
        check_states(ids, models, states)
        for gone in set(self.memory) - set(ids):
            del self.memory[gone]
        team = [self._memory(rid, m.kind) for rid, m in zip(ids, models)]  # looked up once per step
        robots, terms = team_terms(models, states)  # once per step: rows, trace, next update
        values = cfg.tasks.values(terms.points, t)  # h at this step's states: rows and the update
        self._update_specializations(team, models, t, values[0])
        if cfg.mode == "baseline" or psis is None:
            psis = [None] * len(ids)
        pushes = team_pushes(models, states, psis)
        Lg, r = team_rows(models, states, cfg.tasks, cfg.gamma, psis, t, values=values, terms=terms, pushes=pushes)
        s = np.array([m.s for m in team]).reshape(len(ids), cfg.n_tasks)  # as specializations(ids)
        seed = [m.top for m in team]
        if self.idle:  # every task done: stop the team until one is added
            solved = idle_solution(len(ids))
        else:
            power = self.power.step(ids, models, terms.points, charges, seed, cfg.tasks.tasks)
            kinds = [m.kind for m in team]
            needs = team_needs(cfg, self.mission.active_specs(), ids, kinds)
            idle_w = team_idle_w(cfg, ids, kinds, terms, models, Lg, r)
            solved = solve_team(cfg, Lg, r, s, models, seed, needs, power, self.pair_cache, self.events, idle_w)
        top = solved.top
        u, w = safe_inputs(models, states, solved.w, self.events)
        for mem, rt, psi, push, m in zip(team, robots, psis, pushes, np.asarray(top).tolist()):
            mem.x, mem.psi, mem.top, mem.u, mem.terms, mem.push = np.array(rt[0]), psi, int(m), None, rt, push
        self.last_decision = Decision(ids, np.asarray(top), w, u, s, *solved[2:], terms.points, values[0], cfg.task_ids)
        self._t = t
        done = self.mission.check_completion(np.asarray(top).tolist(), -values[0], t or 0.0, cfg.task_ids)
        for tid in done:  # from the next step: nobody holds it
            self.mission.complete(tid, t)
        if done:
            self._sync()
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
        for rid, u in zip(ids, np.asarray(u_applied, dtype=float)):
            self._memory(rid).u = u.copy()

    def skip_update(self, ids: Sequence[str]) -> None:
        """Leave these robots out of the next step's specialization update.

        Parameters
        ----------
        ids : sequence of str
            Robots that did not execute the allocator's commands over the interval to the states of the next
            `step` (a watchdog stop, a late or skipped state: see `mrta.allocator.specialization.judged_input`);
            their s stays as it is for that step.
        """
        for rid in ids:
            if rid in self.memory:
                self.memory[rid].u = None
                self.events["unjudged"] = self.events.get("unjudged", 0) + 1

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
