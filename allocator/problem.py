"""The task-allocation MIQP's data: one home for its inputs and outputs.

Notation follows docs/method.md sec. 1 and 4: N robots, M tasks; for robot i and task m
the CBF row is  Lg[i, m] . u_i + delta[i, m] >= r[i, m].
"""

from __future__ import annotations

from dataclasses import dataclass, field

from mrta.sim.lazy import np  # numpy at first use: an agent reads scenarios without it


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
    """

    Lg: np.ndarray
    r: np.ndarray
    s: np.ndarray
    u_max: np.ndarray
    pi_star: np.ndarray
    T: np.ndarray
    params: Params = field(default_factory=Params)
    prev_top: np.ndarray | None = None  # None: no robot has a previous task

    @property
    def n_robots(self) -> int:
        """N."""
        return self.r.shape[0]

    @property
    def n_tasks(self) -> int:
        """M."""
        return self.r.shape[1]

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
    ) -> Problem:
        """A Problem from array-likes, reshaped to the attributes' shapes (Lg, r, s, u_max, pi_star as
        documented on the class; T default all 1; params default Params(); prev_top default -1: none)."""
        r = np.asarray(r, dtype=float)
        n, m = r.shape
        prev = np.full(n, -1, dtype=int) if prev_top is None else np.asarray(prev_top, dtype=int).reshape(n)
        if np.any((prev < -1) | (prev >= m)):
            raise ValueError(f"prev_top: task indices in [-1, {m}) expected, got {prev.tolist()}")
        return Problem(
            Lg=np.asarray(Lg, dtype=float).reshape(n, m, 2),
            r=r,
            s=np.asarray(s, dtype=float).reshape(n, m),
            u_max=np.asarray(u_max, dtype=float).reshape(n, 2),
            pi_star=np.asarray(pi_star, dtype=float).reshape(m),
            T=np.ones(m) if T is None else np.asarray(T, dtype=float).reshape(m),
            params=params or Params(),
            prev_top=prev,
        )


@dataclass
class Solution:
    """The MIQP's answer; alpha is given as each robot's top task index (`alpha()` for the matrix).

    status "optimal" | "infeasible"; objective; top (N,) int, -1 where
    infeasible; u (N, 2) output velocities, m/s; delta (N, M) slacks; bound, a
    certified lower bound on the optimum; stats (QP solves, rounds);
    infeasible_robots, the robots without a feasible top row.
    """

    status: str  # "optimal" | "infeasible" | "suboptimal" | "unresolved" (see miqp.solve)
    objective: float
    top: np.ndarray  # (N,) int: the task m with alpha[i, m] = 1 (-1 where infeasible)
    u: np.ndarray  # (N, 2)
    delta: np.ndarray  # (N, M)
    bound: float = float("nan")  # certified lower bound on the optimum
    stats: dict = field(default_factory=dict)
    infeasible_robots: list = field(default_factory=list)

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
    """switch_cost * #{i : prev_i >= 0 and top_i != prev_i} (robots without a task pay nothing)."""
    top = np.asarray(top, dtype=int)
    rows = np.flatnonzero(top >= 0)
    return float(np.sum(switch_costs(problem)[rows, top[rows]]))


def eligible_counts(top: np.ndarray, problem: Problem) -> np.ndarray:
    """n_m = #robots with alpha_im = 1 and s_im > 0 (the reference code's projector)."""
    top = np.asarray(top, dtype=int)
    rows = np.flatnonzero(top >= 0)
    rows = rows[problem.s[rows, top[rows]] > 0]
    return np.bincount(top[rows], minlength=problem.n_tasks).astype(float)
