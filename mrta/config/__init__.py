"""Shared runtime, configuration: scenario files (TOML) parsed and validated, and what they imply.

`load_scenario("exp1")` finds a bare name among the scenarios shipped with the
package (mrta/config/scenarios/, also reachable as deploy/scenarios/).
"""

from mrta.config.faults import FaultSpec, load_faults, parse_faults  # noqa: F401 (the package's API)
from mrta.config.scenario import (  # noqa: F401 (the package's API)
    SCENARIO_DIR,
    LearnerSpec,
    RegionSpec,
    RobotSpec,
    Scenario,
    ScenarioError,
    TaskSpec,
    load_scenario,
    parse_scenario,
    resolve_path,
    shipped_scenarios,
)
from mrta.config.team import scenario_allocator, team_config  # noqa: F401
