"""The tie-prone geometry (mrta/config/scenarios/tie.toml): a switching cost settles a flipping allocation.

Two robots mirrored about the line through two goals, on exp1's slope, robust mode,
embedded (deterministic). Measured: with [miqp] switch_cost = 0 the allocation flips
back and forth between the two mirrored assignments from ~33 to ~37 s, 43
switch-backs per robot (task changes undone within 10 steps); with switch_cost =
1e-3 (objective units) none, and the energy sum ends lower (0.038 against 0.119).
"""

from dataclasses import replace

from mrta.config import load_scenario
from mrta.run.embedded import run_embedded
from mrta.run.summary import switch_backs
from mrta.run.trace import energy_sum_series

SWITCH_COST = 1e-3  # objective units: the recommended value (issue 11)
FLIPS_AT_ZERO = 40  # switch_cost 0: at least this many switch-backs over the team (measured 86) ...
FACTOR = 10  # ... and a switch cost cuts them at least this many times (measured: to 0)


def _run(cost: float) -> dict:
    sc = load_scenario("tie")
    return run_embedded(replace(sc, params=replace(sc.params, switch_cost=cost)), "robust", 0).trace.arrays()


def test_a_switch_cost_cuts_the_switch_backs_of_a_near_tie():
    free, settled = _run(0.0), _run(SWITCH_COST)
    n_free = sum(len(switch_backs(free, r)) for r in ("r1", "r2"))
    n_settled = sum(len(switch_backs(settled, r)) for r in ("r1", "r2"))
    assert n_free >= FLIPS_AT_ZERO, n_free  # the geometry is tie-prone: without a cost it flips
    assert n_settled * FACTOR <= n_free, (n_free, n_settled)
    # settling does not cost the tasks: the team ends no farther from its goals
    assert energy_sum_series(settled)[1][-1] <= energy_sum_series(free)[1][-1]
