"""The team filter's isolation: one robot's bad model, state or command never changes what the others are commanded.

`isolating(filter_fn, rows_of)` wraps a team filter (mrta.sim.safety.create_safety_filter's): a robot the
filter cannot steer (its output map singular or not finite, its limits not finite and positive) gets zero
velocity and stays in the QP as a static obstacle at its output point (`Parked`); a robot whose state is not
finite or absurd (beyond STATE_ABS) gets zero and is left out; a non-finite nominal input is filtered from
zero; and when the QP fails, the team is cut into the clusters no bindable pair row links (each cluster's QP
is exactly its share of the team's) and only the clusters that fail stop. Without it any of these stopped
the whole team. `info["isolated"]` maps each robot taken out to why; `info["stopped"]` counts the robots a
failed cluster stopped.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from mrta.sim.filter_rows import FilterRows
from mrta.sim.robotarium import LOOK_AHEAD, ROBOT_RADIUS
from mrta.sim.team_maps import groups, stacked

# a team filter: (models, states, u_nominal (N, 2)) -> (u (N, 2), info)
FilterFn = Callable[[Sequence[Any], Sequence[Any], Any], tuple[np.ndarray, dict[str, Any]]]

SINGULAR = 1e-9  # |det J| below this: the output map cannot be inverted reliably (sound kinds: >= 0.0125)
STATE_ABS = 1e6  # m (or rad): a state entry beyond this is no robot's


@dataclass(frozen=True)
class Parked:
    """A robot the filter cannot steer: a static obstacle at its output point (state (px, py), no input)."""

    kind: str  # the robot's own kind (its margin)
    n_state: ClassVar[int] = 2
    input_limits: ClassVar[tuple[float, float]] = (0.0, 0.0)
    # its body, of unknown heading: within a GRITSbot's radius of a centre up to a look-ahead from the point
    body_radius: ClassVar[float] = ROBOT_RADIUS + LOOK_AHEAD

    def point(self, x: Sequence[float]) -> tuple[float, float]:
        return (float(x[0]), float(x[1]))

    def point_map(self, x: Sequence[float]) -> tuple[tuple[float, ...], tuple[float, float]]:
        return (1.0, 0.0, 0.0, 1.0), (0.0, 0.0)

    def centre(self, x: Sequence[float]) -> tuple[float, float]:
        return (float(x[0]), float(x[1]))

    def centre_map(self, x: Sequence[float]) -> tuple[tuple[float, ...], tuple[float, float]]:
        return (0.0, 0.0, 0.0, 0.0), (0.0, 0.0)  # it does not move

    def centre_velocity(self, x: Sequence[float], xdot: Sequence[float]) -> tuple[float, float]:
        return (0.0, 0.0)


def unsound(model: Any, x: Sequence[float]) -> tuple[str, tuple[float, ...] | None] | None:
    """Why the filter cannot use this robot, and its output point where it has one (then it is parked); None if
    it can."""
    try:  # plain loops over plain floats: this runs for every robot at every step
        xs = x.tolist() if isinstance(x, np.ndarray) else x
        for v in xs:
            if not (math.isfinite(v) and abs(v) <= STATE_ABS):
                return "non-finite or absurd state", None
        p = model.point(xs)
        for v in p:
            if not (math.isfinite(v) and abs(v) <= STATE_ABS):
                return "non-finite output point", None
        for v in model.input_limits:
            if not (math.isfinite(v) and v > 0.0):
                return "limits not finite and positive", p
        J, c = model.point_map(xs)
        for v in (*J, *c):
            if not math.isfinite(v):
                return "non-finite output map", p
        if not abs(J[0] * J[3] - J[1] * J[2]) >= SINGULAR:
            return "singular output map", p
    except (ArithmeticError, ValueError, TypeError):
        return "unusable model", None
    return None


def unsound_team(models: Sequence[Any], states: Sequence[Any]) -> dict[int, tuple[str, tuple[float, ...] | None]]:
    """{i: unsound(models[i], states[i])} of the robots the filter cannot use: the robots of a kind with batch
    maps screened at once by unsound's own tests on the same numbers (mrta.sim.team_maps), and unsound itself
    for those the screen flags and every robot of another model."""
    check: list[int] = []
    for g in groups(models):
        try:
            if not g.batch:
                raise TypeError(g.model)
            X = stacked(states, g.idx, g.model.n_state)
            lim = np.array(g.model.input_limits, dtype=float)
            if not np.isfinite(X).all() or not (np.isfinite(lim).all() and (lim > 0.0).all()):
                raise ValueError(g.model)
            p, J, c = g.model.batch_maps(X)[:3]
        except (ArithmeticError, ValueError, TypeError):
            check.extend(g.idx.tolist())
            continue
        ok = (np.abs(X) <= STATE_ABS).all(axis=1) & np.isfinite(p).all(axis=1) & (np.abs(p) <= STATE_ABS).all(axis=1)
        ok &= np.isfinite(J).all(axis=1) & np.isfinite(c).all(axis=1)
        ok &= np.abs(J[:, 0] * J[:, 3] - J[:, 1] * J[:, 2]) >= SINGULAR
        check.extend(g.idx[~ok].tolist())
    return {i: why for i in sorted(check) if (why := unsound(models[i], states[i])) is not None}


def bindable_clusters(rows_of: FilterRows, models: Sequence[Any], states: Sequence[Any]) -> list[list[int]]:
    """The robots (indices) of each cluster linked by pair rows that some inputs inside the boxes can violate."""
    n = len(models)
    label = list(range(n))

    def root(i: int) -> int:
        while label[i] != i:
            label[i] = label[label[i]]
            i = label[i]
        return i

    xs = [tuple(float(v) for v in x) for x in states]
    for i in range(n):
        m, x = models[i], xs[i]
        p, (J, c), lim = m.point(x), m.point_map(x), m.input_limits
        for j in range(i + 1, n):
            row = rows_of.pair(p, J, c, lim, rows_of.d_of(m.kind), models[j], xs[j])
            if row is None:
                continue
            nx, ny, rhs = row
            Jj, lj = models[j].point_map(xs[j])[0], models[j].input_limits
            reach = _support(J, lim, nx, ny) + _support(Jj, lj, nx, ny)
            if not rhs >= reach * (1.0 + 1e-9) + 1e-12:  # bindable (or not finite: keep them together)
                label[root(i)] = root(j)
    groups: dict[int, list[int]] = {}
    for i in range(n):
        groups.setdefault(root(i), []).append(i)
    return list(groups.values())


def _support(J: Sequence[float], lim: Sequence[float], n0: float, n1: float) -> float:
    return float(abs(n0 * J[0] + n1 * J[2]) * lim[0] + abs(n0 * J[1] + n1 * J[3]) * lim[1])


def isolating(filter_fn: FilterFn, rows_of: FilterRows | None) -> FilterFn:
    """filter_fn with its robots isolated (module doc); rows_of: the filter's rows, for the clusters of a failed QP
    (None: a failed QP stops the whole team, as filter_fn does)."""

    def isolated_fn(models: Sequence[Any], states: Sequence[Any], u_nominal: Any) -> tuple[np.ndarray, dict[str, Any]]:
        n = len(models)
        u_nom = np.array(u_nominal, dtype=float)
        if len(states) != n or u_nom.shape != (n, 2) or any(len(x) != m.n_state for m, x in zip(models, states)):
            return filter_fn(models, states, u_nominal)  # a caller's bug: its own error
        out = unsound_team(models, states)
        u_nom[~np.all(np.isfinite(u_nom), axis=1)] = 0.0
        if not out:  # every robot usable (the common case): the filter's answer as it is
            u_all, info = filter_fn(list(models), list(states), u_nom)
            if info["status"] != "ok" and rows_of is not None and n > 1:
                u_all, stopped = _by_cluster(filter_fn, rows_of, list(models), list(states), u_nom, info)
            else:
                stopped = 0
            info["isolated"], info["stopped"] = {}, stopped
            return np.array(u_all, dtype=float).reshape(n, 2), info
        keep = [i for i in range(n) if i not in out or out[i][1] is not None]
        sub_models = [Parked(models[i].kind) if i in out else models[i] for i in keep]
        sub_states = [np.array(out[i][1]) if i in out else states[i] for i in keep]
        sub_u = np.array([(0.0, 0.0) if i in out else u_nom[i] for i in keep]).reshape(len(keep), 2)
        u_sub, info = filter_fn(sub_models, sub_states, sub_u)
        stopped = 0
        if info["status"] != "ok" and rows_of is not None and len(keep) > 1:
            u_sub, stopped = _by_cluster(filter_fn, rows_of, sub_models, sub_states, sub_u, info)
        u = np.zeros((n, 2))
        for k, i in enumerate(keep):
            if i not in out:
                u[i] = u_sub[k]
        info["isolated"] = {i: why for i, (why, _) in out.items()}
        info["stopped"] = stopped
        return u, info

    return isolated_fn


def _by_cluster(
    filter_fn: FilterFn,
    rows_of: FilterRows,
    models: list[Any],
    states: list[Any],
    u_nom: np.ndarray,
    info: dict[str, Any],
) -> tuple[np.ndarray, int]:
    """The team's QP failed: each cluster filtered on its own, zero only for those that fail. (u, robots stopped)"""
    u = np.zeros((len(models), 2))
    stopped, failed = 0, []
    for group in bindable_clusters(rows_of, models, states):
        u_c, info_c = filter_fn([models[i] for i in group], [states[i] for i in group], u_nom[group])
        if info_c["status"] == "ok":
            u[group] = u_c
        else:
            stopped += sum(not isinstance(models[i], Parked) for i in group)
            failed.append(info_c["reason"])
    if not failed:  # every cluster solved alone: what the team's QP should have answered
        info.update(status="ok", reason="")
    return u, stopped
