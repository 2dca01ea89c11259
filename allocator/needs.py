"""Head counts, requirements and idling (docs/method.md sec. 12): why a set of needs cannot be met, and the
search's branching on a violated requirement.

The search (`miqp`) relaxes the requirement rows sum_i cap_ik alpha_im >= req_mk to capable head counts
in the flow (`capable_counts`; exact with equal capabilities): where the relaxation's
allocation violates one, it branches on a capable robot i not on m, "i takes m" or "i does not take m".
Both children are restrictions of one node's allocations, so each child's bound is at least its parent's and
every allocation of the node is in exactly one child: exact. A node whose allowed robots cannot meet a
requirement even all together is dropped.
"""

from __future__ import annotations

import numpy as np

from mrta import validate
from mrta.allocator.features import MAX_FEATURES
from mrta.allocator.problem import REQUIRE_TOL, Needs


def _task(needs: Needs, m: int, names: tuple[str, ...]) -> str:
    names = names or needs.names
    return f"task {names[m]!r}" if m < len(names) else f"task {m}"


def _feature(k: int, features: tuple[str, ...]) -> str:
    return features[k] if k < len(features) else f"capability {k}"


def needs_reason(
    needs: Needs, available: np.ndarray, names: tuple[str, ...] = (), features: tuple[str, ...] = ()
) -> str:
    """One line naming a task whose needs the robots `available` (indices) cannot meet, by the cheap necessary
    conditions; "" when none of them fails (the needs may still conflict jointly: see `jointly_feasible`)."""
    n = len(available)
    cap = needs.capability[available]
    features = features or needs.features
    for m in range(len(needs.n_min)):
        if needs.n_min[m] > n:
            return f"{_task(needs, m, names)}: n_min {needs.n_min[m]} but only {n} robots"
        if needs.n_min[m] > needs.n_max[m]:
            return f"{_task(needs, m, names)}: n_min {needs.n_min[m]} > n_max {needs.n_max[m]}"
        for k in np.flatnonzero(needs.requires[m] > 0):
            req, most = needs.requires[m, k], np.sort(cap[:, k])[::-1][: max(0, needs.n_max[m])].sum()
            if most < req * (1 - REQUIRE_TOL):
                return (
                    f"{_task(needs, m, names)}: requires {_feature(int(k), features)} {req:g}, but at most "
                    f"{most:g} with {min(n, needs.n_max[m])} of the {n} robots"
                )
    if needs.n_min.sum() > n:
        return f"head counts: n_min sums to {needs.n_min.sum()} over the tasks, but only {n} robots"
    if not needs.allow_idle and np.minimum(needs.n_max, n).sum() < n:
        return f"head counts: n_max sums to {needs.n_max.sum()} < {n} robots, and allow_idle is off"
    return ""


def jointly_feasible(needs: Needs, allowed: np.ndarray | None = None) -> bool:
    """Whether some allocation meets every head count and requirement at once (scipy's HiGHS, costs zero);
    allowed (N, M) bool restricts who may take what (default: anyone anything)."""
    from mrta.allocator.bounded_assignment import assign_milp

    N, M = needs.capability.shape[0], len(needs.n_min)
    costs = np.where(np.ones((N, M), dtype=bool) if allowed is None else allowed, 0.0, np.inf)
    idle = np.zeros(N) if needs.allow_idle else None
    top, _ = assign_milp(
        costs, np.zeros((N, M), dtype=bool), np.zeros((M, 1)), idle, needs.n_min, needs.n_max, needs.capability,
        needs.requires,
    )  # fmt: skip
    return top is not None


def check_needs(needs: Needs, names: tuple[str, ...] = (), features: tuple[str, ...] = ()) -> str:
    """The reason the needs of a whole team cannot be met ("" when they can): a task named where one is
    to blame, else the joint conflict. For files, before any run."""
    reason = needs_reason(needs, np.arange(needs.capability.shape[0]), names, features)
    if reason or jointly_feasible(needs):
        return reason
    return "head counts and requirements cannot be met together by the robots (no allocation satisfies all)"


def capable_counts(needs: Needs, eligible: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The requirements as capable head counts for the flow (sec. 12.2): per task, the feature k that
    needs the most robots of the team's most capable, n_cap = ceil(req / max_i cap_ik), and capable those
    with cap_ik > 0. Every allocation meeting req_mk has that many, so the flow stays a relaxation; with
    equal capabilities it is the requirement itself. (N, M) bool and (M,) int; 0 where a task has no
    requirement or an eligible robot lacks the feature (never, from `Problem.build`)."""
    N, M = eligible.shape
    capable, n_cap = np.zeros((N, M), dtype=bool), np.zeros(M, dtype=np.int64)
    most = needs.capability.max(axis=0, initial=0.0)
    for m, k in np.argwhere(needs.requires > 0):
        req = needs.requires[m, k]
        if most[k] <= 0:
            count = needs.capability.shape[0] + 1  # no robot has it: no allocation meets it
        else:
            count = int(np.ceil((req - REQUIRE_TOL * max(1.0, req)) / most[k] - 1e-9))
        has = needs.capability[:, k] > 0
        if count > n_cap[m] and not np.any(eligible[:, m] & ~has):
            capable[:, m], n_cap[m] = has, count
    return capable, n_cap


def mask_can_meet(needs: Needs, cap: np.ndarray, mask: np.ndarray) -> bool:
    """Whether a node (mask (n, M+1) of who may take what, column M idle; cap its robots' capabilities
    (n, K)) could meet the needs: a necessary condition. Per task: the robots forced onto it (allowed nothing
    else) at most n_max, those allowed at least n_min, and per requirement the forced robots plus the most
    capable others allowed, n_max in all, reach it."""
    M = len(needs.n_min)
    on = mask[:, :M]
    must = on & (mask.sum(axis=1) == 1)[:, None]
    n_must = must.sum(axis=0)
    if np.any(n_must > needs.n_max) or np.any(on.sum(axis=0) < needs.n_min):
        return False
    for m, k in np.argwhere(needs.requires > 0):
        room = max(0, int(needs.n_max[m] - n_must[m]))
        rest = cap[on[:, m] & ~must[:, m], k]
        best = cap[must[:, m], k].sum() + (np.sort(rest)[::-1][:room].sum() if room < rest.size else rest.sum())
        if best < needs.requires[m, k] * (1 - REQUIRE_TOL):
            return False
    return True


def branch(needs: Needs, cap: np.ndarray, top: np.ndarray, mask: np.ndarray) -> list[np.ndarray] | None:
    """None when `top` meets every requirement; else the children of the node `mask` (n, M+1) branching on
    the first violated requirement: [i forced onto m, i kept off m], for the most capable robot i allowed
    on m and not on it (none: [], the node holds no feasible allocation). cap is (n, K), top (n,)."""
    M, K = needs.requires.shape
    have = np.zeros((M, K))
    on = np.flatnonzero(top >= 0)
    np.add.at(have, top[on], cap[on])
    short = needs.requires - have > REQUIRE_TOL * np.maximum(1.0, needs.requires)
    if not short.any():
        return None
    m, k = (int(v) for v in np.argwhere(short)[0])
    candidates = np.flatnonzero((cap[:, k] > 0) & (top != m) & mask[:, m])
    if candidates.size == 0:
        return []
    i = int(candidates[np.argmax(cap[candidates, k])])  # first of the most capable
    forced, kept_off = mask.copy(), mask.copy()
    forced[i] = False
    forced[i, m] = True
    kept_off[i, m] = False
    return [child for child in (forced, kept_off) if mask_can_meet(needs, cap, child)]


def needs_from_maps(
    capabilities: list[dict[str, float]],
    requires: list[dict[str, float]],
    n_min: list[int] | None = None,
    n_max: list[int] | None = None,
    allow_idle: bool = False,
    names: tuple[str, ...] = (),
) -> Needs:
    """Needs from per-robot capability tables and per-task requirement tables (features: their names' union,
    sorted); a feature a robot does not name it has 0 of."""
    features = tuple(sorted({k for table in capabilities + requires for k in table}))
    if len(features) > MAX_FEATURES:  # the matrices are N x K: a bound on K bounds them
        raise validate.Invalid(validate.BAD_SHAPE, f"capabilities: {len(features)} features, at most {MAX_FEATURES}")
    cap = np.array([[table.get(f, 0.0) for f in features] for table in capabilities], dtype=float)
    cap = cap.reshape(len(capabilities), len(features))
    req = np.array([[table.get(f, 0.0) for f in features] for table in requires], dtype=float)
    req = req.reshape(len(requires), len(features))
    return Needs.build(
        len(capabilities), len(requires), n_min, n_max, cap, req, allow_idle, names=names, features=features
    )
