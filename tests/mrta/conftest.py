"""Shared fixtures of the mrta package tests."""

import pytest

from mrta.config import parse_scenario


@pytest.fixture(scope="module")
def scenario():
    """A tiny two-robot, two-task scenario with a slope (plots and Rerun tests)."""
    return parse_scenario(
        {
            "name": "tiny",
            "focus_robot": "a",
            "robots": [
                {"id": "a", "kind": "unicycle", "x": 1.0, "y": 0.4, "theta": 3.14159},
                {"id": "q", "kind": "single_integrator", "x": 1.0, "y": -0.4},
            ],
            "tasks": [
                {"id": "t1", "goal": [-1.0, 0.4], "pi_star": 0.5},
                {"id": "t2", "goal": [-1.0, -0.4], "pi_star": 0.5},
            ],
            "disturbances": [{"id": "slope", "x_min": -0.5, "x_max": 0.2, "y_min": -1.0, "y_max": 1.0, "a": 0.02}],
        }
    )
