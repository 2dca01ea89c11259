"""The safety filters' rows in plain floats, one robot or one pair at a time, and the filters' tuning.

The one home of the rows' arithmetic in floats: the robot's own filter (mrta.sim.robot_filter) and the team
filter's small-team path (mrta.sim.team_floats) use it; the team filter's numpy rows (mrta.sim.team_rows) are
the same rows over arrays. No numpy here: an agent filters its robot's commands with this module alone.
The rows and why: docs/method.md sec. 11.6; the bodies: docs/safety.md sec. 1.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence

from mrta.sim.dynamics import Arena
from mrta.sim.kinds import RobotModel
from mrta.sim.robotarium import BARRIER_GAIN, ROBOT_DIAMETER, SAFETY_RADIUS

# The filters' tuning: one home, both filters import these.
# m/s per robot: covers exp. 1's slope (a = 0.02) plus the unicycle's Euler drift
# (l_p |e^{i omega dt} - 1 - i omega dt| / dt <= 0.011 m/s) with headroom, and
# stays small next to the >= 0.18 m/s a robot can produce in any direction.
# exp. 2's slope (0.2 = v_max) is beyond any margin that leaves robots mobile;
# the recovery rule handles it.
DISTURBANCE_MARGIN = 0.05
MARGIN_BAND = 0.08  # m outside a barrier over which its margin fades out
# Inside a barrier: escape speed recovery_gain * penetration, capped at
# recovery_speed; with the margin that is 0.2 m/s, the robots' top speed (a
# robot on exp. 2's slope needs all of it to hold its ground at a wall).
RECOVERY_SPEED = 0.15
RECOVERY_GAIN = 5.0
# The robot's filter checks the team filter's rows with these tolerances (m/s) before it
# corrects anything: rounding on a wall row; on a pair row also what the robot cannot know,
# the other robot's velocity over the coming interval (it takes the last measured one). Over
# the full exp. 1 and exp. 2 runs, both modes, the team filter's commands exceed the robot's
# pair rows by at most 0.029 m/s (exp. 1 baseline; 0.005 exp. 2 robust; never in the others):
# 0.1 leaves a factor 3, and a pair commanded into each other then stops 0.1 / RECOVERY_GAIN
# = 2 cm inside the safety radius, 4 cm clear of a collision.
WALL_TOLERANCE = 1e-6
PAIR_TOLERANCE = 0.1
# Bodies (docs/safety.md sec. 1): body rows keep centres r_i + r_j + BODY_SLACK apart, BODY_MARGIN beyond the robot
# filter's tolerated penetration; the walls keep the output point wall_margin inside, the body BODY_MARGIN inside.
BODY_MARGIN = 0.01  # m
BODY_SLACK = BODY_MARGIN + PAIR_TOLERANCE / RECOVERY_GAIN
FLAT = 1e-12  # a body row whose gradient is below this norm cannot be moved by the robots: left out
BODY_BAND = 1e-6  # m: a body row's disturbance margin applies inside its barrier only (FilterRows.body_pair)
# A demand of exactly the top speed leaves the QP a zero-width feasible set; keep a sliver of slack.
SUPPORT_SLACK = 1e-4

FEASIBLE = 1e-10  # m/s: a candidate may exceed a row by this much (rounding of the row's own solve)
Row = tuple[float, float, float]  # (n0, n1, rhs): n . (a velocity) <= rhs, m/s
# (A, a, lim): a point moves at A u + a (A row by row), |u| <= lim
Maps = tuple[Sequence[float], Sequence[float], Sequence[float]]
_NORMALS = ((1.0, 0.0), (-1.0, 0.0), (0.0, 1.0), (0.0, -1.0))  # towards x_max, x_min, y_max, y_min


def per_kind(value: float | Mapping[str, float], name: str) -> Callable[[str], float]:
    """A per-kind lookup of a non-negative m/s figure given as one value or {kind: value} (kinds not named: 0)."""
    table = {k: float(v) for k, v in value.items()} if isinstance(value, Mapping) else None
    const = 0.0 if isinstance(value, Mapping) else float(value)
    if not all(math.isfinite(v) and v >= 0.0 for v in [const, *(table or {}).values()]):
        raise ValueError(f"{name} must be finite and >= 0, got {value}")
    return (lambda kind: table.get(kind, 0.0)) if table is not None else (lambda kind: const)


def allowed_speed(
    barrier: float,
    clearance: float,
    margin: float,
    drift: float,
    support: float,
    recovery_speed: float,
    recovery_gain: float,
    band: float,
) -> float:
    """One row's right-hand side "approach speed <= allowed" (mrta.sim.pair_kernel._allowed says why)."""
    allowed = min(barrier, recovery_gain * clearance) if clearance < 0.0 else barrier
    allowed = max(allowed, -recovery_speed)
    allowed = allowed - margin * min(max(1.0 - clearance / band, 0.0), 1.0) + drift
    if math.isfinite(recovery_speed):
        allowed = max(allowed, -(1.0 - SUPPORT_SLACK) * support)
    return allowed


def _support(J: Sequence[float], u_lim: Sequence[float], n0: float, n1: float) -> float:
    """max over |u| <= u_lim of n . J u: the robot's top output speed along n."""
    return float(abs(n0 * J[0] + n1 * J[2]) * u_lim[0] + abs(n0 * J[1] + n1 * J[3]) * u_lim[1])


def wall_margin(boundary_margin: float, model: RobotModel, x: Sequence[float], p: Sequence[float]) -> float:
    """How far (m) the output point p of a robot at state x stays inside the walls, its body then BODY_MARGIN inside."""
    return max(boundary_margin, model.body_radius + math.dist(p, model.centre(x)) + BODY_MARGIN)


class FilterRows:
    """The team filter's rows in plain floats, one robot or one pair at a time: the one home of their arithmetic
    for the robot's own filter (create_robot_filter) and the team filter's small-team path (mrta.sim.safety).

    The parameters are create_robot_filter's; every row is (n0, n1, rhs): "n . (velocity) <= rhs" in m/s.
    """

    def __init__(
        self,
        arena: Arena = Arena(),
        safety_radius: float = SAFETY_RADIUS,
        barrier_gain: float = BARRIER_GAIN,
        boundary_gain: float | None = None,
        boundary_margin: float = ROBOT_DIAMETER / 2,
        cubic: bool = True,
        pair_radius: float = 1.0,
        recovery_speed: float = RECOVERY_SPEED,
        recovery_gain: float = RECOVERY_GAIN,
        disturbance_margin: float | Mapping[str, float] = DISTURBANCE_MARGIN,
        margin_band: float = MARGIN_BAND,
        boundary_disturbance: float | Mapping[str, float] = 0.0,
    ):
        self.arena, self.safety_radius, self.barrier_gain = arena, safety_radius, barrier_gain
        self.b_gain = 0.4 * barrier_gain if boundary_gain is None else boundary_gain
        self.boundary_margin, self.cubic, self.pair_radius = boundary_margin, cubic, pair_radius
        self.rs, self.rg, self.band = float(recovery_speed), float(recovery_gain), float(margin_band)
        self.d_of = per_kind(disturbance_margin, "disturbance_margin")
        self.wall = per_kind(boundary_disturbance, "boundary_disturbance")

    def gamma(self, h: float, gain: float) -> float:
        return gain * h**3 if self.cubic else gain * h

    def pair(
        self,
        p: Sequence[float],
        J: Sequence[float],
        c: Sequence[float],
        lim: Sequence[float],
        d: float,
        m_j: RobotModel,
        x_j: Sequence[float],
    ) -> Row | None:
        """Robot i's pair row with robot j (model m_j at state x_j), (nx, ny, rhs): -e . (w_i - w_j) <= rhs,
        e = (nx, ny) the unit vector from j's output point to p, i's; None beyond pair_radius (j's maps are
        then not computed). J, c: i's point_map; lim: i's input limits; d: i's margin."""
        q = m_j.point(x_j)
        ex, ey = p[0] - q[0], p[1] - q[1]
        if not math.sqrt(ex * ex + ey * ey) < self.pair_radius:
            return None
        maps_j = (*m_j.point_map(x_j), m_j.input_limits)
        return self._between(ex, ey, self.safety_radius, (J, c, lim), maps_j, d + self.d_of(m_j.kind), self.band)

    def body_pair(
        self,
        c: Sequence[float],
        K: tuple[Sequence[float], Sequence[float]],
        lim: Sequence[float],
        d: float,
        radius: float,
        offset: float,
        m_j: RobotModel,
        x_j: Sequence[float],
    ) -> Row | None:
        """Robot i's body row with robot j on the centres (c: i's, K: i's centre_map, d: its margin, radius: its body
        radius, offset: p's distance from c): (nx, ny, rhs), -e . (c_i' - c_j') <= rhs, e from j's centre to i's;
        None beyond pair_radius or where the pair row covers the bodies (docs/safety.md sec. 1: condition (1)).
        The margin applies inside the barrier only (BODY_BAND): outside, it would ask a unicycle's centre for
        separation it may not be able to give two neighbours at once."""
        q = m_j.centre(x_j)
        ex, ey = c[0] - q[0], c[1] - q[1]
        if not math.sqrt(ex * ex + ey * ey) < self.pair_radius:
            return None
        r = radius + m_j.body_radius + BODY_SLACK
        if self.safety_radius >= (r + offset) + math.dist(m_j.point(x_j), q):
            return None
        maps_j = (*m_j.centre_map(x_j), m_j.input_limits)
        return self._between(ex, ey, r, (*K, lim), maps_j, d + self.d_of(m_j.kind), BODY_BAND)

    def _between(self, ex: float, ey: float, r: float, maps_i: Maps, maps_j: Maps, margin: float, band: float) -> Row:
        """A pair row (nx, ny, rhs) for points e = (ex, ey) apart kept r apart; maps (A, a, lim): the points move
        at A u + a, |u| <= lim; margin: the pair's disturbance margin, fading out over band outside."""
        (A, a, lim), (A_j, a_j, lim_j) = maps_i, maps_j
        dist = math.sqrt(ex * ex + ey * ey)
        safe_d = max(dist, 1e-9)
        nx, ny = (ex / safe_d, ey / safe_d) if dist > 1e-9 else (1.0, 0.0)  # coincident: apart along x
        support = _support(A, lim, nx, ny) + _support(A_j, lim_j, nx, ny)
        barrier = self.gamma(dist * dist - r * r, self.barrier_gain) / (2.0 * safe_d)
        drift = nx * (a[0] - a_j[0]) + ny * (a[1] - a_j[1])
        return nx, ny, allowed_speed(barrier, dist - r, margin, drift, support, self.rs, self.rg, band)

    def walls(
        self,
        p: Sequence[float],
        J: Sequence[float],
        c: Sequence[float],
        lim: Sequence[float],
        d_wall: float,
        margin: float | None = None,
    ) -> list[Row]:
        """A robot's four wall rows (n0, n1, rhs): n . w <= rhs, n towards x_max, x_min, y_max, y_min;
        d_wall its wall margin (max of its margin and its kind's disturbance bound); margin: how far p stays inside
        (wall_margin; default boundary_margin)."""
        arena, margin = self.arena, self.boundary_margin if margin is None else margin
        top_x, top_y = abs(J[0]) * lim[0] + abs(J[1]) * lim[1], abs(J[2]) * lim[0] + abs(J[3]) * lim[1]
        dists = (
            arena.x_max - margin - p[0],
            p[0] - arena.x_min - margin,
            arena.y_max - margin - p[1],
            p[1] - arena.y_min - margin,
        )
        return [
            (
                n0,
                n1,
                allowed_speed(
                    self.gamma(dw, self.b_gain),
                    dw,
                    d_wall,
                    -(c[0] * n0 + c[1] * n1),
                    support,
                    self.rs,
                    self.rg,
                    self.band,
                ),
            )
            for (n0, n1), dw, support in zip(_NORMALS, dists, (top_x, top_x, top_y, top_y))
        ]


def box_rows(J: Sequence[float], lim: Sequence[float]) -> tuple[list[Row], tuple[float, float, float, float]] | None:
    """|u| <= lim as four unit rows (n0, n1, b) in w = J u, and J^-1 (row by row); None when J is singular."""
    det = J[0] * J[3] - J[1] * J[2]
    if abs(det) < 1e-12:
        return None
    inv = (J[3] / det, -J[1] / det, -J[2] / det, J[0] / det)  # u = J^-1 w, row by row
    rows = []
    for k in (0, 1):
        r0, r1 = inv[2 * k], inv[2 * k + 1]
        norm = math.hypot(r0, r1)
        rows += [(r0 / norm, r1 / norm, lim[k] / norm), (-r0 / norm, -r1 / norm, lim[k] / norm)]
    return rows, inv


def in_w(rows_u: Sequence[Row], inv: Sequence[float]) -> list[Row]:
    """Rows g . u <= b as unit rows a . w <= b' in w = J u (inv: J^-1 row by row)."""
    rows = [(g0 * inv[0] + g1 * inv[2], g0 * inv[1] + g1 * inv[3], b) for g0, g1, b in rows_u]
    return [(a0 / (n := math.hypot(a0, a1)), a1 / n, b / n) for a0, a1, b in rows]
