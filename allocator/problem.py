"""The task-allocation MIQP's data: one home for its inputs and outputs.

Notation follows docs/method.md sec. 1 and 4: N robots, M tasks; for robot i and task m
the CBF row is  Lg[i, m] . u_i + delta[i, m] >= r[i, m].
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

from mrta.sim.lazy import np  # numpy at first use: an agent reads scenarios without it

if TYPE_CHECKING:
    from numpy.typing import ArrayLike


@dataclass(frozen=True)
class Params:
    """Team-level MIQP constants (docs/method.md sec. 1); the defaults are the scenarios'.

    C weighs the task-distribution term, l the specialization-weighted slack
    term; kappa > 1 is the prioritisation ratio and delta_max > 0 the slack cap
    (big-M), so a top task's slack is at most delta_max / kappa; switch_cost
    (objective units, >= 0) is charged for every robot whose top task changes.
    """

    C: float = 1e3  # weight of the task-distribution term
    l: float = 1e-3  # weight of the specialization-weighted slack term
    kappa: float = 1e4  # prioritisation ratio, > 1
    delta_max: float = 10.0  # slack cap and big-M constant, > 0 (top-task slack <= delta_max/kappa)
    # Objective units charged for every robot whose top task differs from its
    # previous one (issue 11): damps flips between nearly tied allocations.
    # 0 leaves the MIQP of docs/method.md sec. 4 exactly as it was.
    switch_cost: float = 0.0


@dataclass(frozen=True)
class Needs:
    """What the tasks need of the team (docs/method.md sec. 12); every part optional.

    Attributes
    ----------
    n_min, n_max : ndarray of int, shape (M,)
        Bounds on each task's head count: the robots whose top task it is (eligible or not).
    capability : ndarray, shape (N, K)
        Robot i's amount of feature k (a camera: 1.0; a payload: kg), >= 0.
    requires : ndarray, shape (M, K)
        Task m's requirement on feature k: the robots whose top task it is sum to at least this.
    allow_idle : bool
        A robot may have no top task; it then stops (w = 0).
    names, features : tuple of str
        The tasks' and the features' names, for messages only (default: their indices).
    """

    n_min: np.ndarray
    n_max: np.ndarray
    capability: np.ndarray
    requires: np.ndarray
    allow_idle: bool = False
    names: tuple[str, ...] = ()
    features: tuple[str, ...] = ()

    @staticmethod
    def build(
        n_robots: int,
        n_tasks: int,
        n_min: ArrayLike | None = None,
        n_max: ArrayLike | None = None,
        capability: ArrayLike | None = None,
        requires: ArrayLike | None = None,
        allow_idle: bool = False,
        names: tuple[str, ...] = (),
        features: tuple[str, ...] = (),
    ) -> Needs:
        """Needs from array-likes; defaults: no lower bound, at most every robot, no requirements."""
        req = np.zeros((n_tasks, 0)) if requires is None else np.asarray(requires, dtype=float).reshape(n_tasks, -1)
        K = req.shape[1]
        cap = np.zeros((n_robots, K)) if capability is None else np.asarray(capability, dtype=float)
        return Needs(
            n_min=np.zeros(n_tasks, dtype=int) if n_min is None else np.asarray(n_min, dtype=int).reshape(n_tasks),
            n_max=np.full(n_tasks, n_robots) if n_max is None else np.asarray(n_max, dtype=int).reshape(n_tasks),
            capability=cap.reshape(n_robots, K),
            requires=req,
            allow_idle=bool(allow_idle),
            names=tuple(names),
            features=tuple(features),
        )

    @property
    def active(self) -> bool:
        """Whether anything here restricts the allocation."""
        N = self.capability.shape[0]
        return bool(self.allow_idle or np.any(self.n_min > 0) or np.any(self.n_max < N) or np.any(self.requires > 0))

    @property
    def counted(self) -> bool:
        """Whether the head counts bind (the assignment then is a bounded flow)."""
        return bool(np.any(self.n_min > 0) or np.any(self.n_max < self.capability.shape[0]))

    def check_shape(self, n_robots: int, n_tasks: int) -> None:
        """ValueError unless the arrays fit N robots and M tasks."""
        K = self.requires.shape[1] if self.requires.ndim == 2 else -1
        shapes = {
            "n_min": (self.n_min.shape, (n_tasks,)),
            "n_max": (self.n_max.shape, (n_tasks,)),
            "requires": (self.requires.shape, (n_tasks, K)),
            "capability": (self.capability.shape, (n_robots, K)),
        }
        for name, (got, want) in shapes.items():
            if got != want:
                raise ValueError(f"{name}: shape {want} expected, got {got}")

    def lacking(self) -> np.ndarray:
        """(N, M) bool: robot i lacks some capability task m requires (its s_im is zero by construction)."""
        needed = self.requires > 0  # (M, K)
        absent = self.capability <= 0  # (N, K)
        return np.asarray((absent[:, None, :] & needed[None, :, :]).any(axis=2))

    def shortfall(self, top: np.ndarray) -> np.ndarray:
        """(M, K) how far the robots on each task fall short of its requirements (0 where met)."""
        top = np.asarray(top, dtype=int)
        M = self.requires.shape[0]
        have = np.zeros_like(self.requires)
        rows = np.flatnonzero(top >= 0)
        np.add.at(have, top[rows], self.capability[rows])
        need = self.requires - have
        return np.where(need > REQUIRE_TOL * np.maximum(1.0, self.requires), need, 0.0).reshape(M, -1)

    def counts_ok(self, top: np.ndarray) -> bool:
        """Whether every task's head count is within [n_min, n_max] (and no robot idles unless allowed)."""
        top = np.asarray(top, dtype=int)
        n = np.bincount(top[top >= 0], minlength=len(self.n_min))
        return bool(np.all(n >= self.n_min) and np.all(n <= self.n_max) and (self.allow_idle or np.all(top >= 0)))


# A requirement is met when the sum falls short by at most this, relative (capabilities are decimals).
REQUIRE_TOL = 1e-9


@dataclass(frozen=True)
class Problem:
    """One MIQP instance (N robots, M tasks): rows  Lg[i, m] . u_i + delta[i, m] >= r[i, m].

    Attributes
    ----------
    Lg : ndarray, shape (N, M, 2)
        Row gradients in output-velocity space (grad_p h, m).
    r : ndarray, shape (N, M)
        Row right-hand sides, m^2/s.
    s : ndarray, shape (N, M)
        Specializations in [0, 1] (0: the robot cannot do the task).
    u_max : ndarray, shape (N, 2)
        Per-axis output-velocity limits, m/s, > 0.
    pi_star : ndarray, shape (M,)
        Desired fraction of the team per task.
    T : ndarray, shape (M,)
        Task weights in the distribution term, >= 0.
    params : Params
        C, l, kappa, delta_max, switch_cost.
    prev_top : ndarray of int, shape (N,)
        Each robot's previous top task, -1 for none (only params.switch_cost reads it).
    barrier : ndarray, shape (N, 3), optional
        A hard row Lb_i . u_i >= rb_i per robot, as [Lb_x, Lb_y, rb] (rb = -inf: none): the
        persistification barrier of docs/method.md sec. 13, in every pair QP of that robot.
    allowed : ndarray of bool, shape (N, M), optional
        Which top tasks each robot may take (False: alpha_im = 0); None: all.
    idle_w : ndarray, shape (N, 2), optional
        Each robot's output velocity were it idle, m/s, within u_max: towards its park position
        (`mrta.allocator.park`, sec. 12.3); None: the stop, w = 0.
    """

    Lg: np.ndarray
    r: np.ndarray
    s: np.ndarray
    u_max: np.ndarray
    pi_star: np.ndarray
    T: np.ndarray
    params: Params = field(default_factory=Params)
    prev_top: np.ndarray | None = None  # None: no robot has a previous task
    needs: Needs | None = None  # head counts, requirements, idling (docs/method.md sec. 12); None: none
    barrier: np.ndarray | None = None  # (N, 3) [Lb_x, Lb_y, rb]; None: no robot has one (sec. 13)
    allowed: np.ndarray | None = None  # (N, M) bool; None: every top task allowed
    idle_w: np.ndarray | None = None  # (N, 2) an idle robot's w (its park drive); None: the stop (sec. 12.3)

    @property
    def allow_idle(self) -> bool:
        """Whether a robot may have no top task (docs/method.md sec. 12.3)."""
        return self.needs is not None and self.needs.allow_idle

    @property
    def n_robots(self) -> int:
        """N."""
        return int(self.r.shape[0])

    @property
    def n_tasks(self) -> int:
        """M."""
        return int(self.r.shape[1])

    @staticmethod
    def build(
        Lg: np.ndarray,
        r: np.ndarray,
        s: np.ndarray,
        u_max: np.ndarray,
        pi_star: np.ndarray,
        T: np.ndarray | None = None,
        params: Params | None = None,
        prev_top: np.ndarray | None = None,
        needs: Needs | None = None,
        barrier: np.ndarray | None = None,
        allowed: np.ndarray | None = None,
        idle_w: np.ndarray | None = None,
    ) -> Problem:
        """A Problem from array-likes, reshaped to the attributes' shapes (Lg, r, s, u_max, pi_star as
        documented on the class; T default all 1; params default Params(); prev_top default -1: none).
        With needs, s is zero where a robot lacks a capability the task requires (sec. 12.2); barrier,
        allowed default None: no hard rows, every top task allowed (sec. 13); idle_w default None: an idle
        robot stops (sec. 12.3), else finite and within u_max (ValueError)."""
        r = np.asarray(r, dtype=float)
        n, m = r.shape
        prev = np.full(n, -1, dtype=int) if prev_top is None else np.asarray(prev_top, dtype=int).reshape(n)
        if np.any((prev < -1) | (prev >= m)):
            raise ValueError(f"prev_top: task indices in [-1, {m}) expected, got {prev.tolist()}")
        s = np.asarray(s, dtype=float).reshape(n, m)
        if needs is not None:
            needs.check_shape(n, m)
            s = np.where(needs.lacking(), 0.0, s)
        u_max = np.asarray(u_max, dtype=float).reshape(n, 2)
        if idle_w is not None:
            idle_w = np.asarray(idle_w, dtype=float).reshape(n, 2)
            if not np.all(np.abs(idle_w) <= u_max * (1 + 1e-12)):  # NaN fails too
                raise ValueError("idle_w: finite output velocities within u_max expected")
        return Problem(
            Lg=np.asarray(Lg, dtype=float).reshape(n, m, 2),
            r=r,
            s=s,
            u_max=u_max,
            pi_star=np.asarray(pi_star, dtype=float).reshape(m),
            T=np.ones(m) if T is None else np.asarray(T, dtype=float).reshape(m),
            params=params or Params(),
            prev_top=prev,
            needs=None if needs is None or not needs.active else needs,
            barrier=None if barrier is None else np.asarray(barrier, dtype=float).reshape(n, 3),
            allowed=None if allowed is None else np.asarray(allowed, dtype=bool).reshape(n, m),
            idle_w=idle_w,
        )


@dataclass
class Solution:
    """The MIQP's answer; alpha is given as each robot's top task index (`alpha()` for the matrix).

    status "optimal" | "infeasible"; objective; top (N,) int, -1 where
    infeasible or idle; u (N, 2) output velocities, m/s; delta (N, M) slacks; bound, a
    certified lower bound on the optimum; stats (QP solves, rounds);
    infeasible_robots, the robots without a feasible top row; reason, one line.
    """

    status: str  # "optimal" | "infeasible" | "suboptimal" | "unresolved" (see miqp.solve)
    objective: float
    top: np.ndarray  # (N,) int: the task m with alpha[i, m] = 1 (-1 where infeasible)
    u: np.ndarray  # (N, 2)
    delta: np.ndarray  # (N, M)
    bound: float = float("nan")  # certified lower bound on the optimum
    stats: dict[str, Any] = field(default_factory=dict)
    infeasible_robots: list[int] = field(default_factory=list)
    reason: str = ""  # why the status is not "optimal", when the search knows (a task's needs unmet)

    def alpha(self, n_tasks: int) -> np.ndarray:
        """The allocation as a 0/1 matrix (N, n_tasks), one 1 per feasible robot."""
        a = np.zeros((len(self.top), n_tasks), dtype=int)
        for i, m in enumerate(self.top):
            if m >= 0:
                a[i, m] = 1
        return a


def distribution_cost(counts: np.ndarray, problem: Problem) -> float:
    """C * sum_m T_m (pi*_m - n_m / N)^2 for eligible head-counts n_m."""
    pi = np.asarray(counts, dtype=float) / problem.n_robots
    return float(problem.params.C * np.sum(problem.T * (problem.pi_star - pi) ** 2))


def switch_costs(problem: Problem) -> np.ndarray:
    """(N, M) cost of each top task from the switch term alone: switch_cost where a robot
    with a previous top task (prev_top >= 0) would take another one, else 0.

    A per-(robot, task) constant, so it adds to the pair costs c_i(m) and to
    their lower bounds alike, and the exact search stays exact.
    """
    N, M = problem.r.shape
    cost = np.zeros((N, M))
    sc = problem.params.switch_cost
    if sc == 0.0 or problem.prev_top is None:
        return cost
    prev = np.asarray(problem.prev_top)
    has = prev >= 0
    cost[has] = sc
    cost[np.flatnonzero(has), prev[has]] = 0.0
    return cost


def switch_cost_of(top: np.ndarray, problem: Problem) -> float:
    """switch_cost * #{i : prev_i >= 0 and top_i != prev_i}; top_i = -1 is idle when the problem
    allows it (a change, charged), else infeasible (not part of the objective, nothing charged)."""
    top = np.asarray(top, dtype=int)
    rows = np.flatnonzero(top >= 0)
    paid = float(np.sum(switch_costs(problem)[rows, top[rows]]))
    if problem.allow_idle and problem.prev_top is not None:
        paid += problem.params.switch_cost * int(np.sum((top < 0) & (np.asarray(problem.prev_top) >= 0)))
    return paid


def idle_slacks(problem: Problem) -> np.ndarray:
    """(N, M) each robot's least slacks were it idle: delta_n = max(0, r_n - Lg_n . w) at its idle w."""
    w = np.zeros((problem.n_robots, 2)) if problem.idle_w is None else problem.idle_w
    least: np.ndarray = np.maximum(problem.r - np.einsum("nmk,nk->nm", problem.Lg, w), 0.0)
    return least


def idle_costs(problem: Problem) -> np.ndarray:
    """(N,) each robot's cost with no top task (docs/method.md sec. 12.3): its w is fixed, the stop (w = 0)
    or its park drive (`idle_w`), and its slacks take their least values delta_n = max(0, r_n - Lg_n . w), so
    it pays ||w||^2 + l sum_n s_n delta_n^2 (+ switch_cost when it had a task); +inf when some delta_n >
    delta_max (that w breaks a task row even at the slack cap) or that w breaks the robot's hard row
    (Lb . w < rb: the barrier of sec. 13 sends it to a station)."""
    p = problem.params
    least = idle_slacks(problem)
    cost = p.l * np.sum(problem.s * least**2, axis=1)
    if problem.idle_w is not None:
        cost = cost + np.sum(problem.idle_w**2, axis=1)
    if p.switch_cost > 0 and problem.prev_top is not None:
        cost = cost + p.switch_cost * (np.asarray(problem.prev_top) >= 0)
    holds = np.all(least <= p.delta_max, axis=1)
    if problem.barrier is not None:
        w = np.zeros((problem.n_robots, 2)) if problem.idle_w is None else problem.idle_w
        holds &= ~(problem.barrier[:, 2] > np.sum(problem.barrier[:, :2] * w, axis=1))
    return np.where(holds, cost, np.inf)


def eligible_counts(top: np.ndarray, problem: Problem) -> np.ndarray:
    """n_m = #robots with alpha_im = 1 and s_im > 0 (the reference code's projector)."""
    top = np.asarray(top, dtype=int)
    rows = np.flatnonzero(top >= 0)
    rows = rows[problem.s[rows, top[rows]] > 0]
    return np.bincount(top[rows], minlength=problem.n_tasks).astype(float)
