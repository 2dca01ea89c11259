"""mrta.sim.dynamics.true_step for a whole team at once: the same numbers, kind by kind over arrays.

An agent's body steps one robot with true_step in plain floats; the world steps 1000 of them a step, where
the per-robot Python costs ~9 ms. Here every robot of one model (mrta.sim.team_maps.groups) is saturated,
pushed by the regions, moved (the kind's batch_moved) and wrapped in numpy, operation for operation as
true_step does in floats (Python's float % is numpy's np.mod), so a lock-step team of agents still moves bit
for bit like the embedded run. A model without batch methods, or a state that is not finite, takes true_step.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from mrta.sim.dynamics import DisturbanceRegion, true_step
from mrta.sim.team_maps import cos_sin, groups, stacked


def _wrap(a: np.ndarray) -> np.ndarray:
    """mrta.sim.kinds.wrap_angle over an array."""
    out: np.ndarray = math.pi - np.mod(math.pi - a, 2.0 * math.pi)
    return out


def _group_step(
    model: Any, X: np.ndarray, U: np.ndarray, dt: float, regions: Sequence[DisturbanceRegion]
) -> tuple[np.ndarray, ...]:
    """(x[k+1], xdot, u, u_d) of robots of one model at states X (m, n_state) commanded U (m, 2)."""
    hi = np.array(model.input_limits, dtype=float)
    u = np.minimum(np.maximum(U, -hi), hi)
    u_d = u.copy()
    acting = [r for r in regions if model.kind in r.affects]
    if acting:
        p = model.batch_maps(X)[0]
        k = model.heading_index
        ch = cos_sin(X[:, k])[0] if k is not None else np.ones(len(X))
        for r in acting:
            inside = (r.x_min <= p[:, 0]) & (p[:, 0] <= r.x_max) & (r.y_min <= p[:, 1]) & (p[:, 1] <= r.y_max)
            u_d[:, 0] = np.where(inside, u_d[:, 0] + r.a * ch, u_d[:, 0])
    x_next, h = model.batch_moved(X, u_d, dt), model.heading_index
    if h is not None:
        x_next[:, h] = _wrap(x_next[:, h])
    d = x_next - X
    if h is not None:
        d[:, h] = _wrap(d[:, h])  # the heading crossed +-pi: the true turn
    return x_next, d / dt, u, u_d


def true_steps(
    models: Sequence[Any], states: Sequence[Any], u_cmd: np.ndarray, dt: float, regions: Sequence[DisturbanceRegion]
) -> tuple[list[np.ndarray], list[np.ndarray], np.ndarray, np.ndarray]:
    """(x[k+1] per robot, xdot per robot, u (n, 2), u_d (n, 2)): true_step of every robot."""
    n = len(models)
    xs: list[Any] = [None] * n
    xdots: list[Any] = [None] * n
    u, u_d = np.empty((n, 2)), np.empty((n, 2))
    for g in groups(models):
        X = stacked(states, g.idx, g.model.n_state)
        if g.batch and hasattr(g.model, "batch_moved") and np.isfinite(X).all():
            x1, xd, u[g.idx], u_d[g.idx] = _group_step(g.model, X, u_cmd[g.idx], dt, regions)
            for i, a, b in zip(g.idx.tolist(), x1, xd):
                xs[i], xdots[i] = a, b
            continue
        for i in g.idx.tolist():
            s = true_step(g.model, [float(v) for v in states[i]], u_cmd[i].tolist(), dt, regions)
            xs[i], xdots[i], u[i], u_d[i] = np.array(s.x), np.array(s.xdot), s.u, s.u_d
    return xs, xdots, u, u_d
