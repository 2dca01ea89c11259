"""The robot-kind registry: the shipped kinds declare what the rest reads, and a third kind is one module
plus its registration (here: a class in this file and one dict entry) for the world, the learner,
the wire, the scenario parser, the embedded run, plots and the Rerun view."""

from dataclasses import dataclass
from typing import ClassVar

import numpy as np
import pytest

from mrta.sim.kinds import ROBOT_KINDS, KindStyle, RobotModel, SingleIntegrator, Unicycle, ground_kinds, wrap_heading


@dataclass(frozen=True)
class Omni:
    """A third kind: an omnidirectional ground robot (state [x, y], input [vx, vy] in the world frame, 0.3 m/s)
    that, unlike the quadcopter, feels the ground's slopes."""

    speed_max: float = 0.3

    kind: ClassVar[str] = "omni"
    n_state: ClassVar[int] = 2
    heading_index: ClassVar[int | None] = None
    on_ground: ClassVar[bool] = True
    n_features: ClassVar[int] = 2
    input_names: ClassVar[tuple] = ("vx", "vy")
    twist_fields: ClassVar[tuple] = ("linear.x", "linear.y")
    style: ClassVar[KindStyle] = KindStyle("omni robot", "-.", 0.08, heading_arrow=False)
    body_radius: ClassVar[float] = 0.08

    @property
    def u_max(self):
        return np.array([self.speed_max, self.speed_max])

    @property
    def output_speed_limit(self):
        return 0.2

    def f(self, x):
        return np.zeros(2)

    def g(self, x):
        return np.eye(2)

    def output(self, x):
        return np.array(x[:2], dtype=float)

    def output_jacobian(self, x):
        return np.eye(2)

    def input_from_output_velocity(self, x, w):
        return np.array(w, dtype=float)

    def state_from_output(self, p, theta=0.0):
        return np.array(p[:2], dtype=float)

    @staticmethod
    def features(X):
        return np.array(np.asarray(X, dtype=float)[..., :2])

    @classmethod
    def state_from_pose(cls, x, y, theta=0.0):
        return np.array([x, y])

    # plain floats (an agent's simulated body and its own safety filter)
    @classmethod
    def pose_state(cls, x, y, theta=0.0):
        return (float(x), float(y))

    @property
    def input_limits(self):
        return (self.speed_max, self.speed_max)

    def moved(self, x, u, dt):
        return (x[0] + u[0] * dt, x[1] + u[1] * dt)

    def point(self, x):
        return (float(x[0]), float(x[1]))

    def point_map(self, x):
        return (1.0, 0.0, 0.0, 1.0), (0.0, 0.0)

    def point_velocity(self, x, xdot):
        return (float(xdot[0]), float(xdot[1]))

    def centre(self, x):
        return (float(x[0]), float(x[1]))

    def centre_map(self, x):
        return (1.0, 0.0, 0.0, 1.0), (0.0, 0.0)

    def centre_velocity(self, x, xdot):
        return (float(xdot[0]), float(xdot[1]))


@pytest.fixture
def omni(monkeypatch):
    monkeypatch.setitem(ROBOT_KINDS, "omni", Omni)
    return Omni


@pytest.mark.parametrize("cls", [Unicycle, SingleIntegrator])
def test_shipped_kinds_implement_the_protocol(cls):
    model = cls()
    assert isinstance(model, RobotModel) and ROBOT_KINDS[cls.kind] is cls
    x = cls.state_from_pose(0.3, -0.2, 1.0)
    assert x.shape == (cls.n_state,) and cls.features(x).shape == (cls.n_features,)
    assert model.output_jacobian(x).shape == (2, cls.n_state)
    w = np.array([0.05, -0.1])  # the output point moves with the commanded velocity
    assert np.allclose(model.output_jacobian(x) @ model.g(x) @ model.input_from_output_velocity(x, w), w)


@pytest.mark.parametrize("cls", [Unicycle, SingleIntegrator])
def test_the_float_methods_are_the_array_methods(cls):
    """What an agent runs without numpy (pose_state, input_limits, moved, point, point_map, point_velocity)
    is what the allocator runs with it, to rounding (math.cos against np.cos)."""
    model = cls()
    rng = np.random.default_rng(3)
    for _ in range(50):
        pose = rng.uniform([-1.5, -0.9, -np.pi], [1.5, 0.9, np.pi])
        x = cls.state_from_pose(*pose)
        assert cls.pose_state(*pose) == tuple(x)
        assert model.input_limits == tuple(model.u_max)
        u, xdot, dt = rng.uniform(-1, 1, 2) * model.u_max, rng.normal(0, 0.2, cls.n_state), 0.033
        Jp = model.output_jacobian(x)
        J, c = model.point_map(tuple(x))
        np.testing.assert_allclose(model.point(tuple(x)), model.output(x), rtol=0, atol=1e-15)
        np.testing.assert_allclose(np.reshape(J, (2, 2)), Jp @ model.g(x), rtol=0, atol=1e-15)
        np.testing.assert_allclose(c, Jp @ model.f(x), rtol=0, atol=1e-15)
        np.testing.assert_allclose(model.point_velocity(tuple(x), tuple(xdot)), Jp @ xdot, rtol=0, atol=1e-15)
        np.testing.assert_allclose(
            model.moved(tuple(x), tuple(u), dt), x + (model.f(x) + model.g(x) @ u) * dt, rtol=0, atol=1e-15
        )


def test_heading_wrapping_follows_the_declaration():
    assert wrap_heading(Unicycle(), np.array([0.0, 0.0, 3 * np.pi / 2]))[2] == pytest.approx(-np.pi / 2)
    assert np.array_equal(wrap_heading(SingleIntegrator(), np.array([7.0, 8.0])), [7.0, 8.0])
    assert ground_kinds() == ("unicycle",)


def test_a_third_kind_runs_everywhere_once_registered(omni, tmp_path):
    from mrta import wire
    from mrta.config import parse_scenario
    from mrta.learner.gp import GPConfig, features
    from mrta.run.embedded import run_embedded
    from mrta.run.outputs import write_run
    from mrta.run.plot_style import kind_label, kind_linestyle

    assert ground_kinds() == ("unicycle", "omni")  # a slope acts on it by default
    assert wire.KINDS["omni"] == 2 and "omni" in wire.KINDS
    msg = wire.RobotState(robot="o1", step=0, seq=0, t=0.0, kind="omni", x=(0.1, 0.2), xdot=(0.0, 0.0), u=(0.0, 0.0))
    assert wire.decode(wire.encode(msg), wire.RobotState) == msg
    assert GPConfig(kind="omni").n_state == 2 and features("omni", np.zeros(2)).shape == (2,)
    assert kind_label("omni") == "omni robot" and kind_linestyle("omni") == "-."
    sc = parse_scenario(
        {
            "name": "omni",
            "duration": 3.0,
            "robots": [
                {"id": "u", "kind": "unicycle", "x": 1.0, "y": 0.4, "theta": 3.14159},
                {"id": "o", "kind": "omni", "x": 1.0, "y": -0.4},
            ],
            "tasks": [
                {"id": "t1", "goal": [-1.0, 0.4], "pi_star": 0.5},
                {"id": "t2", "goal": [-1.0, -0.4], "pi_star": 0.5},
            ],
            "disturbances": [{"id": "slope", "x_min": 0.5, "x_max": 1.6, "y_min": -1.0, "y_max": 1.0, "a": 0.05}],
        }
    )
    assert sc.regions[0].affects == ("unicycle", "omni")
    res = run_embedded(sc, mode="baseline")
    rows = [r for r in res.trace.rows if r["robot"] == "o"]
    assert rows[-1]["kind"] == "omni" and rows[-1]["px"] < rows[0]["px"]  # it drove towards its goal
    write_run(res, tmp_path, wall_time=1.0)
    assert (tmp_path / "arena.png").stat().st_size > 0 and (tmp_path / "recording.rrd").stat().st_size > 0


@pytest.mark.parametrize("cls", [Unicycle, SingleIntegrator])
def test_the_centre_moves_by_its_centre_map(cls):
    """What the filters' body rows rest on (docs/safety.md sec. 1): one Euler step moves the body's centre by
    (K u + k) dt, K and k from centre_map; centre_velocity is dc/dx xdot; the centre is the pose a state is made
    from."""
    model = cls()
    rng = np.random.default_rng(4)
    for pose in rng.uniform([-1.5, -0.9, -np.pi], [1.5, 0.9, np.pi], size=(100, 3)):
        x = cls.pose_state(*pose)
        assert model.centre(x) == pytest.approx(tuple(pose[:2]), abs=1e-15)
        u, dt = tuple(rng.uniform(-1, 1, 2) * model.u_max), 0.033
        K, k = model.centre_map(x)
        moved = np.subtract(model.centre(model.moved(x, u, dt)), model.centre(x)) / dt
        np.testing.assert_allclose(moved, np.reshape(K, (2, 2)) @ u + k, rtol=0, atol=1e-12)
        xdot = np.subtract(model.moved(x, u, dt), x) / dt
        np.testing.assert_allclose(model.centre_velocity(x, tuple(xdot)), moved, rtol=0, atol=1e-12)
    assert 0.0 < cls.body_radius < 1.0
