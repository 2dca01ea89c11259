"""Column arrays (the Robotarium's rps layout): poses (3, N) in, inputs (2, N) out, the filter with rps's signature."""

import re

import numpy as np
import pytest

from mrta.sim import SingleIntegrator, Unicycle, pose_filter, poses_from_states, safety_filter, states_from_poses

TEAM = [Unicycle(), SingleIntegrator(), Unicycle()]
POSES = np.array([[0.0, 0.12, 0.5], [0.0, 0.0, -0.4], [0.3, 9.9, -2.0]])  # the integrator's theta is ignored


def test_states_from_poses_takes_each_kinds_share_of_its_column():
    states = states_from_poses(TEAM, POSES)
    assert [x.shape for x in states] == [(3,), (2,), (3,)]
    assert np.array_equal(states[0], POSES[:, 0]) and np.array_equal(states[1], POSES[:2, 1])
    back = poses_from_states(states)
    assert back.shape == (3, 3) and np.array_equal(back[:, [0, 2]], POSES[:, [0, 2]]) and back[2, 1] == 0.0


def test_one_model_stands_for_the_whole_team():
    assert len(states_from_poses(Unicycle(), POSES)) == 3


@pytest.mark.parametrize(
    "models, poses, message",
    [
        (TEAM[:2], POSES, "2 robot models for 3 columns"),
        (Unicycle(), POSES[:2], "a unicycle needs 3"),
        (Unicycle(), np.zeros((4, 3)), "shape (3, N)"),
        (Unicycle(), np.zeros(3), "shape (3, N)"),
    ],
)
def test_bad_shapes_are_named(models, poses, message):
    with pytest.raises(ValueError, match=re.escape(message)):
        states_from_poses(models, poses)


def test_pose_filter_is_the_filter_on_columns():
    """Two robots driving head-on inside the safety radius: the certificate must change their inputs."""
    filt = safety_filter()
    certificate = pose_filter(filt, TEAM)
    dxu = np.array([[0.2, -0.2, 0.0], [0.0, 0.0, 0.0]])  # robot 0 forwards (+x), the integrator towards it (-x)
    safe = certificate(dxu, POSES)
    expected, info = filt(TEAM, states_from_poses(TEAM, POSES), dxu.T)
    assert info["qp"] and not np.allclose(expected, dxu.T)  # the filter did act here
    assert safe.shape == (2, 3) and np.array_equal(safe, expected.T)
    with pytest.raises(ValueError, match=r"shape \(2, 3\)"):
        certificate(dxu.T, POSES)
