"""The team check's "on one spot" search (mrta.config.needs): bucketed in cells, it names the same pair as the
check of every pair in order would, on positions drawn around the diameter and on cell edges."""

from __future__ import annotations

import math
from types import SimpleNamespace

from hypothesis import given
from hypothesis import strategies as st

from mrta.config.needs import _first_close_pair
from mrta.sim.robotarium import ROBOT_DIAMETER

D = ROBOT_DIAMETER


def every_pair(robots: list) -> tuple[int, int] | None:
    """The reference: each robot against each earlier one, in order."""
    for a in range(len(robots)):
        for b in range(a):
            if math.hypot(robots[a].x - robots[b].x, robots[a].y - robots[b].y) < D:
                return b, a
    return None


# coordinates on a lattice of half diameters, nudged by a few ulps or by up to a diameter: pairs at exactly,
# just under and just over one diameter apart, on and across the cells' edges, negative and far out
coordinate = st.builds(
    lambda k, nudge, ulps, scale: (k * D / 2 + nudge) * scale + ulps * math.ulp(max(1.0, abs(k * D))),
    st.integers(-40, 40),
    st.one_of(st.just(0.0), st.floats(-D, D)),
    st.integers(-3, 3),
    st.sampled_from([1.0, 1.0, 10.0, 1e-3]),
)
teams = st.lists(st.builds(lambda x, y: SimpleNamespace(x=x, y=y), coordinate, coordinate), max_size=30)


@given(teams)
def test_the_bucketed_search_names_the_pair_every_pair_in_order_names(robots):
    assert _first_close_pair(robots) == every_pair(robots)


def test_a_pair_just_under_one_diameter_across_a_cell_edge_is_found():
    edge = 2 * D  # a cell's edge
    robots = [SimpleNamespace(x=edge - D / 2, y=0.0), SimpleNamespace(x=math.nextafter(edge + D / 2, 0.0), y=0.0)]
    assert _first_close_pair(robots) == every_pair(robots) == (0, 1)
    apart = [robots[0], SimpleNamespace(x=robots[0].x + D, y=0.0)]
    assert _first_close_pair(apart) is None and every_pair(apart) is None
