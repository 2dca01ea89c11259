"""Scenario files (TOML): the team, the tasks, the disturbances and every parameter, validated.

A bad file is rejected with the key and the reason (`ScenarioError`). Every
parameter has a default with its unit; see deploy/scenarios/exp1.toml for a
commented example. Bare names (`exp1`) are looked up in deploy/scenarios/.
The method's defaults have one home, the cores that use them (`Params`,
`Gamma`, `mrta.allocator.specialization.BETA`, the Robotarium's in `mrta.sim.robotarium`), which
`allocator.TeamConfig` takes its defaults from as well.
"""

from __future__ import annotations

from dataclasses import MISSING, dataclass, field, fields, replace
from pathlib import Path
from typing import Any

from mrta import validate
from mrta.allocator.mission import TaskSpec, parse_task  # noqa: F401 (TaskSpec: mrta.config re-exports it)
from mrta.allocator.problem import Params
from mrta.allocator.rows import Gamma
from mrta.allocator.specialization import BETA
from mrta.allocator.tasks import TaskSet
from mrta.config.batteries import Battery, attach_batteries, kind_batteries
from mrta.config.events import parse_events
from mrta.config.faults import parse_faults
from mrta.config.files import SCENARIO_DIR, ScenarioError, read_toml, resolve_path, shipped_scenarios  # noqa: F401 (re-exported)
from mrta.config.grid import robot_tables
from mrta.config.guests import parse_team
from mrta.config.needs import check_team, kind_capabilities, robot_capabilities, with_capabilities, with_parks
from mrta.flags import MAX_SECONDS, MAX_STEPS
from mrta.sim.dynamics import Arena, DisturbanceRegion
from mrta.sim.kinds import ROBOT_KINDS, ground_kinds
from mrta.sim.lazy import np  # numpy at first use: an agent reads scenarios without it
from mrta.sim.robotarium import BARRIER_GAIN, DT, ROBOT_DIAMETER, SAFETY_RADIUS


@dataclass(frozen=True)
class RobotSpec:
    id: str
    kind: str  # a robot kind (mrta.sim.kinds.ROBOT_KINDS): "unicycle" | "single_integrator"
    x: float  # m, the body's position (for a unicycle its centre, not the look-ahead point)
    y: float  # m
    theta: float = 0.0  # rad (ignored for single integrators)
    s: tuple = ()  # initial specialization per task, in [0, 1]; default 1 for every task
    capabilities: tuple = ()  # ((feature, amount), ...): its own and its kind's ([capabilities]), docs/method.md sec. 12
    battery: Battery | None = None  # mrta.sim.battery.Battery; None: no battery (mrta.config.batteries)
    park: tuple = ()  # (x, y) m where it goes when idle (docs/method.md sec. 12.3); (): it stops where it is


@dataclass(frozen=True)
class RegionSpec:
    id: str
    x_min: float
    x_max: float
    y_min: float
    y_max: float
    a: float  # m/s: u_d = u + a cos(theta) [1, 0]
    affects: tuple = field(default_factory=ground_kinds)  # robot kinds; default: those on the ground


@dataclass(frozen=True)
class LearnerSpec:
    k_c: float = 2.0  # box half-width in standard deviations
    d_max: float = 0.10  # m/s (state-space units per second), cap on every psi
    capacity: int = 200  # samples kept per model
    model: str = ""  # a-priori model file; empty: collect and train before the run (cached)
    collect_steps: int = 2400  # length of the a-priori data-collection drive, steps per robot
    share: str = "robot"  # one disturbance model per "robot", or per robot "kind" (fed by all its robots)
    # online learning (`--online`): when refits happen
    refit_samples: int = 25  # refit a model as soon as this many new samples are stored
    refit_every: float = 2.0  # s: and at least this often if it has any new sample
    optimize_every: int = 5  # re-optimise the hyperparameters every this many refits (or when the data doubled)
    # steps, deterministic online (embedded, lock-step): a refit started at step k is used from step k + this
    # (about what a round of fits takes in real time at dt = 33 ms: docs/performance.md sec. 5)
    refit_delay: int = 3


@dataclass(frozen=True)
class Scenario:
    name: str
    robots: tuple
    tasks: tuple
    regions: tuple = ()
    duration: float = 60.0  # s of simulated time
    dt: float = DT  # s, the Robotarium's step
    params: Params = field(default_factory=Params)
    gamma: Gamma = field(default_factory=Gamma)  # linear, gain 0.08 1/s
    beta: float = BETA  # specialization update rate beta_1 (1 / unit of h)
    safety_radius: float = SAFETY_RADIUS  # m, collision barrier
    barrier_gain: float = BARRIER_GAIN
    # one QP per independent cluster of robots (sim/safety.py); false: one QP for the whole team
    safety_decompose: bool = True
    learner: LearnerSpec = field(default_factory=LearnerSpec)
    focus_robot: str = ""  # the robot whose specialization the plots follow
    description: str = ""
    source: str = ""
    faults: tuple = ()  # FaultSpec (mrta/config/faults.py): what `mrta launch` does to which process, when
    events: tuple = ()  # EventSpec (mrta/config/events.py): the mission's timeline
    arena: Arena = field(default_factory=Arena)  # m: the walls; default the Robotarium's
    open: bool = False  # [team] open: robots not in the list may join while it runs (mrta/config/guests.py)
    allow_idle: bool = False  # [team] allow_idle: a robot may hold no task (docs/method.md sec. 12)
    kind_capabilities: tuple = ()  # ((kind, ((feature, amount), ...)), ...): [capabilities] of kinds, a guest's
    kind_batteries: tuple = ()  # ((kind, Battery), ...): a guest's battery (mrta.config.batteries.kind_batteries)
    kind_parks: tuple = ()  # ((kind, (x, y)), ...): a guest's park ([park] of kinds, with allow_idle)

    @property
    def steps(self) -> int:
        return int(round(self.duration / self.dt))

    def leaves_at(self, rid: str) -> float | None:
        """When a remove_robot event takes robot `rid` out of the team (s), or None."""
        return next((e.at for e in self.events if e.op == "remove_robot" and e.value == rid), None)

    @property
    def robot_ids(self) -> list:
        return [r.id for r in self.robots]

    @property
    def task_ids(self) -> list:
        return [t.id for t in self.tasks]

    def models(self) -> list:
        return [ROBOT_KINDS[r.kind]() for r in self.robots]

    def initial_states(self) -> list:
        return [ROBOT_KINDS[r.kind].state_from_pose(r.x, r.y, r.theta) for r in self.robots]

    def initial_specializations(self) -> np.ndarray:
        return np.array([r.s if r.s else (1.0,) * len(self.tasks) for r in self.robots], dtype=float)

    def task_set(self) -> TaskSet:
        """The tasks, in order, as the allocator evaluates them."""
        return TaskSet(t.task for t in self.tasks)

    def safety_options(self) -> dict:
        """Keyword arguments of mrta.sim.safety's filters (the team's and each robot's): radius, gain, and each kind's
        disturbance bound from the regions (mrta.sim.world.disturbance_bound), which the walls must hold against."""
        from mrta.sim.dynamics import disturbance_bound
        from mrta.sim.robots import ROBOT_KINDS

        regions = self.world_regions()
        return dict(
            arena=self.arena,
            safety_radius=self.safety_radius,
            barrier_gain=self.barrier_gain,
            boundary_disturbance={k: disturbance_bound(regions, k) for k in ROBOT_KINDS},
        )

    def world_regions(self) -> list:
        return [DisturbanceRegion(g.x_min, g.x_max, g.y_min, g.y_max, g.a, tuple(g.affects)) for g in self.regions]


# ---- parsing -----------------------------------------------------------------------------


def default(cls, name: str):
    """The default of dataclass `cls`'s field `name`, a factory's too: the dataclasses above are the one home
    of every default (a plain one is also the class attribute, e.g. Scenario.dt)."""
    f = next(f for f in fields(cls) if f.name == name)
    factory: Any = f.default_factory
    return factory() if f.default is MISSING else f.default


def _check_keys(table: dict, allowed: set, where: str) -> None:
    validate.known_keys(table, allowed, where)


BIG = 1e6  # weights and gains at most (with MIN_DT, MAX_DT: ranges a run can finish in and a solver works with)
MIN_DT, MAX_DT = 1e-3, 1.0  # s


def _num(table: dict, key: str, where: str, default=None, **bounds):
    """table[key] checked by validate.number(**bounds); `default` when absent (None: required)."""
    if key not in table and default is not None:
        return default
    return validate.number(validate.required(table, key, where), where + key, **bounds)


def _str(table: dict, key: str, where: str, default=None) -> str:
    if key not in table and default is not None:
        return default
    return validate.text(validate.required(table, key, where), where + key)


def _id(table: dict, where: str) -> str:
    return validate.identifier(validate.required(table, "id", where), where + "id")


def _tables(data: dict, key: str, where: str = "") -> list:
    v = data.get(key, [])
    if not isinstance(v, list) or not all(isinstance(t, dict) for t in v):
        raise ScenarioError(f"{where}{key}: expected an array of tables ([[{key}]])")
    return v


def _table(data: dict, key: str) -> dict:
    v = data.get(key, {})
    if not isinstance(v, dict):
        raise ScenarioError(f"{key}: expected a table ([{key}])")
    return v


def parse_scenario(data: dict, source: str = "") -> Scenario:
    """A dict (parsed TOML) -> validated Scenario, or ScenarioError naming the key."""
    try:
        return _parse_scenario(data, source)
    except validate.Invalid as exc:
        raise ScenarioError(str(exc)) from None


_TOP = set(
    "name description duration dt beta focus_robot arena robots robot_grid tasks disturbances miqp gamma safety learner faults events team capabilities battery park".split()
)  # the top-level keys


def _parse_scenario(data: dict, source: str) -> Scenario:
    _check_keys(data, _TOP, "")
    arena = _parse_arena(_table(data, "arena"))
    tasks = _parse_tasks(data, arena)
    tables = robot_tables(data, arena)  # [[robots]], then each [[robot_grid]]'s
    robots = with_capabilities(_parse_robots(tables, len(tasks), arena), _table(data, "capabilities"))
    robots = attach_batteries(data, tables, robots, tasks)
    team = _table(data, "team")
    allow_idle = check_team(robots, tasks, team)
    robots, kind_parks = with_parks(data, tables, robots, arena, team)
    regions = [_parse_region(g, f"disturbances[{k}].") for k, g in enumerate(_tables(data, "disturbances"))]
    params = _parse_miqp(_table(data, "miqp"))
    gamma = _parse_gamma(_table(data, "gamma"))
    safety = _table(data, "safety")
    learner = _parse_learner(_table(data, "learner"))
    focus = _str(data, "focus_robot", "", robots[0].id)
    if focus not in [r.id for r in robots]:
        raise ScenarioError(f"focus_robot: {focus!r} is not a robot of this scenario")
    duration, dt = _parse_clock(data)
    faults = parse_faults(data.get("faults", []), [r.id for r in robots], duration)
    events = parse_events(data.get("events", []), tasks, [r.id for r in robots], duration)
    return Scenario(
        name=validate.identifier(data["name"], "name")
        if "name" in data
        else Path(source or "scenario").stem,  # out/NAME
        robots=tuple(robots),
        tasks=tuple(tasks),
        regions=tuple(regions),
        duration=duration,
        dt=dt,
        params=params,
        gamma=gamma,
        beta=_num(data, "beta", "", Scenario.beta, lo=0.0, hi=1e3),
        safety_radius=_num(safety, "radius", "safety.", Scenario.safety_radius, positive=True, hi=1.0),
        barrier_gain=_num(safety, "gain", "safety.", Scenario.barrier_gain, positive=True, hi=BIG),
        safety_decompose=_parse_decompose(safety),
        learner=learner,
        focus_robot=focus,
        description=_str(data, "description", "", Scenario.description),
        source=source,
        faults=faults,
        events=events,
        arena=arena,
        open=parse_team({k: v for k, v in team.items() if k != "allow_idle"}),
        allow_idle=allow_idle,
        kind_capabilities=kind_capabilities(_table(data, "capabilities")),
        kind_batteries=kind_batteries(data),
        kind_parks=kind_parks,
    )


def _parse_tasks(data: dict, arena: Arena) -> list:
    tasks = [parse_task(t, f"tasks[{k}].", arena=arena) for k, t in enumerate(_tables(data, "tasks"))]
    if not tasks:
        raise ScenarioError("tasks: at least one [[tasks]] entry is needed")
    return tasks


def _parse_arena(table: dict) -> Arena:
    """[arena]: x_min, x_max, y_min, y_max in m, within 1 km of the origin (default the Robotarium's), and
    at least two robots wide."""
    keys, d = ("x_min", "x_max", "y_min", "y_max"), Arena()
    _check_keys(table, set(keys), "arena.")
    bounds = {k: _num(table, k, "arena.", getattr(d, k), lo=-1e3, hi=1e3) for k in keys}
    for lo, hi in (("x_min", "x_max"), ("y_min", "y_max")):
        if bounds[hi] - bounds[lo] < 2 * ROBOT_DIAMETER:
            raise ScenarioError(f"arena.{hi}: the arena must be at least {2 * ROBOT_DIAMETER:g} m wide ({lo} < {hi})")
    return Arena(**bounds)


def _parse_robots(tables: list, M: int, arena: Arena) -> list:
    """The robots' (where, table) (mrta.config.grid.robot_tables), each inside the arena with one
    specialization per task (M of them)."""
    robots = []
    for where, r in tables:
        _check_keys(r, {"id", "kind", "x", "y", "theta", "s", "capabilities", "battery", "park"}, where)
        kind = _str(r, "kind", where)
        if kind not in ROBOT_KINDS:
            raise ScenarioError(f"{where}kind: {kind!r} is not one of {', '.join(ROBOT_KINDS)}")
        s = validate.vector(r.get("s", [1.0] * M), f"{where}s", M, lo=0.0, hi=1.0)  # one per task, in [0, 1]
        spec = RobotSpec(
            _id(r, where),
            kind,
            _num(r, "x", where),
            _num(r, "y", where),
            _num(r, "theta", where, RobotSpec.theta, lo=-1e3, hi=1e3),
            s,
            robot_capabilities(r, where),
        )
        if not arena.contains((spec.x, spec.y), margin=ROBOT_DIAMETER / 2):
            raise ScenarioError(f"{where}x: robot {spec.id} at ({spec.x}, {spec.y}) is outside the arena")
        robots.append(spec)
    if not robots:
        raise ScenarioError("robots: at least one [[robots]] or [[robot_grid]] entry is needed")
    return robots


def _parse_region(g: dict, where: str) -> RegionSpec:
    _check_keys(g, {"id", "x_min", "x_max", "y_min", "y_max", "a", "affects"}, where)
    affects = g.get("affects", list(default(RegionSpec, "affects")))
    if not (isinstance(affects, list) and all(a in ROBOT_KINDS for a in affects)):
        raise ScenarioError(f"{where}affects: expected a list of robot kinds ({', '.join(ROBOT_KINDS)})")
    rid = _id(g, where)
    x_min, x_max, y_min, y_max = (_num(g, key, where, lo=-1e3, hi=1e3) for key in ("x_min", "x_max", "y_min", "y_max"))
    spec = RegionSpec(rid, x_min, x_max, y_min, y_max, _num(g, "a", where, lo=-10.0, hi=10.0), tuple(affects))  # a: m/s
    if spec.x_min >= spec.x_max or spec.y_min >= spec.y_max:
        raise ScenarioError(f"{where}x_min: the region is empty (need x_min < x_max and y_min < y_max)")
    return spec


def _parse_miqp(miqp: dict) -> Params:
    _check_keys(miqp, {"C", "l", "kappa", "delta_max", "switch_cost"}, "miqp.")
    d = Params()
    params = Params(
        C=_num(miqp, "C", "miqp.", d.C, lo=0.0, hi=BIG),
        l=_num(miqp, "l", "miqp.", d.l, lo=0.0, hi=BIG),
        kappa=_num(miqp, "kappa", "miqp.", d.kappa, positive=True, hi=BIG),
        delta_max=_num(miqp, "delta_max", "miqp.", d.delta_max, positive=True, hi=BIG),
        switch_cost=_num(miqp, "switch_cost", "miqp.", d.switch_cost, lo=0.0, hi=BIG),
    )
    if params.kappa <= 1:
        raise ScenarioError(f"miqp.kappa: must be > 1, got {params.kappa}")
    return params


def _parse_gamma(gam: dict) -> Gamma:
    _check_keys(gam, {"kind", "gain"}, "gamma.")
    try:
        dg = default(Scenario, "gamma")
        return Gamma(_str(gam, "kind", "gamma.", dg.kind), _num(gam, "gain", "gamma.", dg.gain, positive=True, hi=1e3))
    except ValueError as exc:
        raise ScenarioError(f"gamma.kind: {exc}") from exc


def _parse_decompose(safety: dict) -> bool:
    """[safety]'s keys checked and its `decompose` flag (its radius and gain are read with the rest)."""
    _check_keys(safety, {"radius", "gain", "decompose"}, "safety.")
    decompose = safety.get("decompose", Scenario.safety_decompose)
    if not isinstance(decompose, bool):
        raise ScenarioError(f"safety.decompose: must be true or false, got {decompose!r}")
    return decompose


def _parse_learner(lrn: dict) -> LearnerSpec:
    _check_keys(lrn, {f.name for f in fields(LearnerSpec)}, "learner.")
    dl = LearnerSpec()
    steps = dict(positive=True, integer=True, hi=MAX_STEPS)
    learner = LearnerSpec(
        k_c=_num(lrn, "k_c", "learner.", dl.k_c, positive=True, hi=100.0),
        d_max=_num(lrn, "d_max", "learner.", dl.d_max, positive=True, hi=10.0),
        capacity=_num(lrn, "capacity", "learner.", dl.capacity, positive=True, integer=True, hi=10_000),
        model=_str(lrn, "model", "learner.", dl.model),
        collect_steps=_num(lrn, "collect_steps", "learner.", dl.collect_steps, **steps),
        share=_str(lrn, "share", "learner.", dl.share),
        refit_samples=_num(lrn, "refit_samples", "learner.", dl.refit_samples, **steps),
        refit_every=_num(lrn, "refit_every", "learner.", dl.refit_every, positive=True, hi=MAX_SECONDS),
        optimize_every=_num(lrn, "optimize_every", "learner.", dl.optimize_every, **steps),
        refit_delay=_num(lrn, "refit_delay", "learner.", dl.refit_delay, positive=True, integer=True, hi=10_000),
    )
    if learner.share not in ("robot", "kind"):  # mrta.learner.online.SHARES (not imported: robots read scenarios too)
        raise ScenarioError(f"learner.share: {learner.share!r} is not one of robot, kind")
    return learner


def _parse_clock(data: dict) -> tuple:
    """(duration, dt) in s, with a step count from 1 to MAX_STEPS."""
    duration = _num(data, "duration", "", Scenario.duration, positive=True, hi=MAX_SECONDS)
    dt = _num(data, "dt", "", Scenario.dt, lo=MIN_DT, hi=MAX_DT)
    if round(duration / dt) > MAX_STEPS or round(duration / dt) < 1:
        raise ScenarioError(
            f"duration: {duration:g} s at dt = {dt:g} s is {round(duration / dt)} steps, from 1 to {MAX_STEPS} allowed"
        )
    return duration, dt


def load_scenario(name: str) -> Scenario:
    path = resolve_path(name)
    data = read_toml(path)
    try:
        scenario = parse_scenario(data, str(path))
    except ScenarioError as exc:
        raise ScenarioError(f"{path}: {exc}") from exc
    if scenario.learner.model and not Path(scenario.learner.model).is_absolute():
        scenario = replace(scenario, learner=replace(scenario.learner, model=str(path.parent / scenario.learner.model)))
    return scenario
