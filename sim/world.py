"""The simulated world: the team's states stepped by the true dynamics, safety counts.

No I/O. The robots' *nominal* models live in sim/kinds/; the world adds what
the controllers do not know: the paper's input disturbance u_d = u + a cos(theta)
[1, 0]^T inside rectangular regions (sec. V), acting only on the robot kinds it
names. One robot's physics (and the arena, the regions) is mrta.sim.dynamics, in plain
floats, which an agent's simulated body steps with too. Everything is deterministic.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from functools import lru_cache
from typing import Any

import numpy as np

from mrta.sim.battery import Battery, Station, body_charge_step
from mrta.sim.dynamics import (  # noqa: F401  (re-exported: the world's arena, regions and physics)
    Arena,
    DisturbanceRegion,
    disturbance_bound,
    disturbed_input,
    saturate,
    true_step,
)
from mrta.sim.kinds import RobotModel, heading, wrap_angle
from mrta.sim.robotarium import DT, ROBOT_DIAMETER
from mrta.sim.team_maps import groups, team_maps
from mrta.sim.team_physics import true_steps

LIMIT_TOL = 1e-9

__all__ = [
    "DT",
    "ROBOT_DIAMETER",
    "Arena",
    "DisturbanceRegion",
    "SafetyMonitor",
    "StepResult",
    "World",
    "count_violations",
    "disturbed_input",
    "heading",
    "saturate",
    "true_step",
    "wrap_angle",
]


@dataclass
class StepResult:
    states: list[np.ndarray]  # x[k+1] per robot
    u_applied: np.ndarray  # (N, 2) saturated command: the learner's u
    u_disturbed: np.ndarray  # (N, 2) what the physics saw (ground truth, for tests/plots)
    xdot: list[np.ndarray]  # measured (x[k+1] - x[k]) / dt, angle difference wrapped
    charges: list[float | None] | None = None  # battery charge at k+1 per robot (J), None: no battery


class World:
    """Robot ids, models and states (a list: state lengths differ by kind), stepped in place."""

    def __init__(
        self,
        ids: Sequence[str],
        models: Sequence[RobotModel],
        states: Sequence[np.ndarray],
        regions: Sequence[DisturbanceRegion] = (),
        batteries: Sequence[Battery | None] | None = None,
        stations: Sequence[Station] = (),
    ):
        """batteries: each robot's battery (None: none), charged at `stations` (mrta.sim.battery)."""
        if not len(ids) == len(models) == len(states):
            raise ValueError(f"{len(ids)} ids, {len(models)} models, {len(states)} states")
        self.ids = list(ids)
        self.models = list(models)
        self.states = [np.array(x, dtype=float) for x in states]
        for rid, m, x in zip(self.ids, self.models, self.states):
            if x.shape != (m.n_state,):
                raise ValueError(f"robot {rid}: state shape {x.shape}, {m.kind} needs ({m.n_state},)")
        self.regions = tuple(regions)
        self.batteries = list(batteries) if batteries is not None else [None] * len(self.ids)
        self.charges = [b.start if b is not None else None for b in self.batteries]
        self.stations = tuple(stations)
        self.t = 0.0
        self.k = 0

    def remove(self, rid: str) -> None:
        """Robot `rid` leaves the world (it left the team: a remove_robot event)."""
        i = self.ids.index(rid)
        del self.ids[i], self.models[i], self.states[i], self.batteries[i], self.charges[i]

    @property
    def n(self) -> int:
        return len(self.models)

    def outputs(self) -> np.ndarray:
        """(N, 2) output points p."""
        return np.array([m.output(x) for m, x in zip(self.models, self.states)]).reshape(-1, 2)

    def step(self, u_cmd: np.ndarray, dt: float = DT) -> StepResult:
        u_cmd = np.asarray(u_cmd, dtype=float)
        if u_cmd.shape != (self.n, 2):
            raise ValueError(f"u_cmd shape {u_cmd.shape}, expected ({self.n}, 2)")
        if not np.all(np.isfinite(u_cmd)):
            # Refuse loudly rather than poison every later state with NaN.
            raise ValueError(f"non-finite command at step {self.k}: {u_cmd}")
        # the one physics, as an agent's SimBody steps (true_step), every robot of a kind at once
        states, xdots, u, u_d = true_steps(self.models, self.states, u_cmd, dt, self.regions)
        self.charges = [
            body_charge_step(m, b, e, x.tolist(), ui, dt, self.stations) if b is not None and e is not None else None
            for m, b, e, x, ui in zip(self.models, self.batteries, self.charges, self.states, u.tolist())
        ]
        self.states = states
        self.t += dt
        self.k += 1
        return StepResult([x.copy() for x in states], u, u_d, xdots, list(self.charges))


def _point(model: RobotModel, x: Sequence[float] | np.ndarray, of: str = "point") -> tuple[float, float]:
    try:
        at = model.centre if of == "centre" else model.point
        return at(np.asarray(x, dtype=float).tolist())
    except (ValueError, OverflowError):  # math.cos(+-inf): not a point (numpy's cos would give NaN too)
        return (math.nan, math.nan)


@lru_cache(maxsize=64)
def upper_pairs(n: int) -> tuple[np.ndarray, np.ndarray]:
    """(i, j) of every robot pair i < j of a team of n, in np.triu_indices order (cached, so read only)."""
    i, j = np.triu_indices(n, 1)
    i.flags.writeable = j.flags.writeable = False
    return i, j


def _least(d: np.ndarray) -> float:
    least = float(np.fmin.reduce(d)) if d.size else float("inf")  # NaN only if no pair has a finite one
    return least if math.isfinite(least) or least == math.inf else float("nan")


# Beyond this many robots only the pairs that can be the closest or overlap are measured (a k-d tree):
# all n (n - 1) / 2 pairs of a 1000-robot team cost ~20 ms a step.
ALL_PAIRS_UP_TO = 64


def _near_pairs(p: np.ndarray, c: np.ndarray, radii: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(i, j) of a set of pairs holding the closest output points, the closest centres, the least clearance
    and every overlap: the nearest neighbours' distances bound each least, and pairs within those bounds
    (plus twice the largest radius) are all that can reach it."""
    from scipy.spatial import cKDTree

    pairs = []
    for q, extra in ((p, 0.0), (c, 2.0 * float(radii.max()))):
        tree = cKDTree(q)
        d, k = tree.query(q, k=2)
        reach = float(d[:, 1].min()) * (1.0 + 1e-9) + 1e-12  # the closest pair's distance, rounding allowed
        if extra:  # the least clearance is at most a nearest pair's; an overlap is within the radii
            clear = d[:, 1] - radii - radii[k[:, 1]]
            reach = max(float(clear.min()), 0.0) * (1.0 + 1e-9) + 1e-12 + extra
        pairs.append(tree.query_pairs(reach, output_type="ndarray"))
    both = np.unique(np.concatenate(pairs), axis=0) if sum(len(x) for x in pairs) else np.zeros((0, 2), int)
    return both[:, 0], both[:, 1]


def count_violations(
    models: Sequence[RobotModel],
    states: Sequence[np.ndarray],
    u_cmd: np.ndarray | None = None,
    arena: Arena = Arena(),
    tol: float = LIMIT_TOL,
) -> dict[str, Any]:
    """Safety violations in one configuration (and the command sent in it), of the robots' bodies.

    collisions: pairs whose bodies overlap (centres closer than the sum of their radii, body_radius);
    out_of_arena: robots whose body is not inside the arena (its centre closer to a wall than its radius);
    limit_violations: robots whose command exceeds |u| <= u_max by more than tol;
    nonfinite: robots with a NaN/inf state or command;
    min_distance: the closest pair's distance between output points and between body centres (m), and the
    least body clearance (centre distance less the two radii: negative when they overlap).
    """
    n = len(models)
    maps = team_maps(models, states)
    if maps is not None:
        p, c = maps.p, maps.centre
    else:  # a state not finite: robot by robot, a point math cannot give is NaN
        p = np.array([_point(m, x) for m, x in zip(models, states)], dtype=float).reshape(n, 2)
        c = np.array([_point(m, x, "centre") for m, x in zip(models, states)], dtype=float).reshape(n, 2)
    radii, lims = np.empty(n), np.empty((n, 2))
    for g in groups(models):
        radii[g.idx], lims[g.idx] = g.model.body_radius, g.model.input_limits
    finite = np.isfinite(p).all(axis=1)
    r = radii
    inside = (arena.x_min + r <= c[:, 0]) & (c[:, 0] <= arena.x_max - r)  # as Arena.contains: NaN is not inside
    inside &= (arena.y_min + r <= c[:, 1]) & (c[:, 1] <= arena.y_max - r)
    out = int(np.count_nonzero(~inside))
    least = {"output_points": float("inf"), "centres": float("inf"), "body_clearance": float("inf")}
    collisions = 0
    if n >= 2:
        i, j = (
            _near_pairs(p, c, radii)
            if n > ALL_PAIRS_UP_TO and np.isfinite(p).all() and np.isfinite(c).all()
            else upper_pairs(n)
        )
        point_d = np.hypot(*(p[i] - p[j]).T)
        clearance = np.hypot(*(c[i] - c[j]).T) - radii[i] - radii[j]
        collisions = int(np.count_nonzero(~(clearance >= 0.0)))  # NaN counts as a collision
        least = {
            "output_points": _least(point_d),
            "centres": _least(np.hypot(*(c[i] - c[j]).T)),
            "body_clearance": _least(clearance),
        }
    limits = 0
    if u_cmd is not None:
        u = np.asarray(u_cmd, dtype=float).reshape(n, 2)
        limits = int(np.count_nonzero(~(np.abs(u) <= lims + tol).all(axis=1)))  # NaN is a violation
        finite &= np.isfinite(u).all(axis=1)
    return {
        "collisions": collisions,
        "out_of_arena": out,
        "limit_violations": limits,
        "nonfinite": n - int(np.count_nonzero(finite)),
        "min_distance": least,
    }


class SafetyMonitor:
    """Call `update` every step; `totals` sums the counts (robot-steps / pair-steps) and keeps the least distances
    over the run (count_violations' min_distance: output points, body centres, body clearance)."""

    KEYS = ("collisions", "out_of_arena", "limit_violations", "nonfinite")

    def __init__(self, arena: Arena = Arena(), tol: float = LIMIT_TOL):
        self.arena, self.tol = arena, tol
        self._totals = {k: 0 for k in self.KEYS}
        self.steps = 0
        self.min_distance = {"output_points": float("inf"), "centres": float("inf"), "body_clearance": float("inf")}

    def update(
        self, models: Sequence[RobotModel], states: Sequence[np.ndarray], u_cmd: np.ndarray | None = None
    ) -> dict[str, Any]:
        step = count_violations(models, states, u_cmd, self.arena, self.tol)
        for k in self.KEYS:
            self._totals[k] += step[k]
        self.steps += 1
        for k, d in step["min_distance"].items():
            if d < self.min_distance[k] or math.isnan(self.min_distance[k]):  # fmin: a NaN step changes nothing
                self.min_distance[k] = d
        return step

    @property
    def totals(self) -> dict[str, Any]:
        return {**self._totals, "steps": self.steps, "min_distance": dict(self.min_distance)}
