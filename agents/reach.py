"""How far a robot's output point moves and how far its safety filter's rows reach (agents/guard.py uses both):
pure functions of the robots' models, the regions and the filter's parameters.
"""

from __future__ import annotations

import math

from mrta.sim.dynamics import disturbance_bound
from mrta.sim.filter_rows import BODY_SLACK, DISTURBANCE_MARGIN, MARGIN_BAND, PAIR_TOLERANCE, allowed_speed

PAIR_RADIUS = 1.0  # m: the filter's (mrta.sim.robot_filter.create_robot_filter's default): no row beyond it
PDOT_CAP = 1.5  # a neighbour's measured output-point velocity is believed up to this times its kind's top speed


def point_speed(model, regions, maps: str = "point_map") -> float:
    """A bound (m/s) on how fast a robot's output point moves: sum_k |J e_k| u_max_k, plus the regions' push
    (maps "centre_map": its body centre's, K for J; the push moves the centre as much).

    J = dp/dx g is R(theta) diag(1, l_p) for a unicycle and I for a single integrator, so the bound does not
    depend on the state, and it holds for an Euler step too (the unicycle's centre moves v dt, its look-ahead
    point turns l_p omega dt at most); a push of size a on the input moves the point by at most |a| (J's first
    column is a unit vector for both)."""
    J, _ = getattr(model, maps)(model.pose_state(0.0, 0.0, 0.0))
    lim = model.input_limits
    return math.hypot(J[0], J[2]) * lim[0] + math.hypot(J[1], J[3]) * lim[1] + disturbance_bound(regions, model.kind)


def row_radius(model, models: dict, speeds: tuple, safety_radius: float, barrier_gain: float) -> float:
    """A distance (m) between output points beyond which the robot filter's rows for robot `model` and any other
    robot (the pair row on the output points, the body row on the centres) cannot be violated by an input inside
    `model`'s box, whatever both states (module doc). speeds: (point_speed, its "centre_map" one) per kind.

    The pair row says -e.w <= rhs - e.pdot_j + PAIR_TOLERANCE; robot_fn drops it as inviolable when its right-hand
    side is at least this robot's top speed along e (<= speed[kind]) times (1 + 1e-9) plus 1e-12. For d beyond
    the margin band rhs >= the barrier gamma(d^2 - r^2) / 2d (cubic, mrta.sim.robot_filter's), increasing in d; the
    drift term n.(c_i - c_j) is 0 for every kind here (f = 0; checked), and |pdot_j| <= PDOT_CAP speed[kind_j].
    The body row is the same on the centres, at least d minus the two output points' offsets from their centres
    apart, with the centres' speeds and radius r_i + r_j + BODY_SLACK. Found by bisection, plus a millimetre for
    the rounding of the distances; PAIR_RADIUS when no distance below it holds (or a kind has a drift)."""
    kinds = (model, *models.values())
    x0 = [m.pose_state(0.3, -0.2, 0.7) for m in kinds]
    if any(m.point_map(x)[1] != (0.0, 0.0) or m.centre_map(x)[1] != (0.0, 0.0) for m, x in zip(kinds, x0)):
        return PAIR_RADIUS
    speed, cspeed = speeds
    offset = {m.kind: max(_offset(m, th) for th in (0.0, 1.0, 2.0, 3.0, -1.0, -2.0)) for m in kinds}
    off = offset[model.kind] + max(offset.values())
    r_c = model.body_radius + max(m.body_radius for m in kinds) + BODY_SLACK
    need = speed[model.kind] * (1.0 + 1e-6) + 1e-9 + PDOT_CAP * max(speed.values()) - PAIR_TOLERANCE
    need_c = cspeed[model.kind] * (1.0 + 1e-6) + 1e-9 + PDOT_CAP * max(cspeed.values()) - PAIR_TOLERANCE

    def beyond(d: float, r: float, need: float) -> bool:
        clearance = d - r
        if clearance < MARGIN_BAND:
            return False
        barrier = barrier_gain * (d * d - r * r) ** 3 / (2.0 * d)
        return allowed_speed(barrier, clearance, 2 * DISTURBANCE_MARGIN, 0.0, 0.0, math.inf, 0.0, MARGIN_BAND) >= need

    def holds(d: float) -> bool:
        return beyond(d, safety_radius, need) and beyond(d - off, r_c, need_c)

    if not holds(PAIR_RADIUS):
        return PAIR_RADIUS
    lo, hi = safety_radius, PAIR_RADIUS
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        lo, hi = (lo, mid) if holds(mid) else (mid, hi)
    return min(hi + 1e-3, PAIR_RADIUS)


def _offset(model, theta: float) -> float:
    """How far the output point is from the body's centre at heading theta."""
    x = model.pose_state(0.0, 0.0, theta)
    return math.dist(model.point(x), model.centre(x))
