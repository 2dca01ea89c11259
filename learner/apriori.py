"""A-priori disturbance models, as in the paper: a data-collection drive, then one GP set per robot (or per kind).

Each robot drives alone through the arena (random waypoints, seeded) in the
scenario's world, so it crosses the disturbance regions with many headings;
its samples y = xdot - f(x) - g(x) u go into a bounded SampleBuffer and
train its DisturbanceGP. With share="kind" the drives of all robots of a kind
fill one buffer (in robot order) and train one model, which serves them all.
The team's models are stored in one .npz ("bundle") keyed by robot id; `team_models` caches bundles by a hash of what defines them.
"""

from __future__ import annotations

import hashlib
import json
import os
import tempfile
from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from mrta.learner.dataset import SampleBuffer, residual_label
from mrta.learner.gp import DisturbanceGP, GPConfig, model_from_bytes, model_to_bytes
from mrta.sim.dynamics import DisturbanceRegion
from mrta.sim.kinds import RobotModel
from mrta.sim.world import Arena, World

BUNDLE_VERSION = 1
WAYPOINT_GAIN = 1.0  # 1/s, proportional go-to-waypoint law of the collection drive


def waypoint_drive(
    model: RobotModel,
    world: World,
    low: Sequence[float] | np.ndarray,
    high: Sequence[float] | np.ndarray,
    rng: np.random.Generator,
    dt: float,
    steps: int,
    keep_in: Arena | None = None,
) -> Iterator[tuple[np.ndarray, Any]]:
    """Robot 0 of `world` drives to random waypoints drawn in the box [low, high] (the next one once within
    5 cm), its output point at most at the model's speed limit; with `keep_in`, it heads back to the middle
    whenever it is pushed within 0.1 m of that arena's walls. Yields (its state before the step, World's step)."""
    goal = rng.uniform(low, high)
    limit = model.output_speed_limit
    for _ in range(steps):
        x = world.states[0]
        p = model.output(x)
        if np.linalg.norm(goal - p) < 0.05:
            goal = rng.uniform(low, high)
        w = np.clip(WAYPOINT_GAIN * (goal - p), -limit, limit)
        if keep_in is not None and not keep_in.contains(p, margin=0.1):  # pushed towards a wall
            w = np.clip(-p, -limit, limit)
        yield x, world.step(model.input_from_output_velocity(x, w)[None, :], dt)


def collect_samples(
    model: RobotModel,
    regions: Sequence[DisturbanceRegion],
    steps: int,
    seed: int,
    dt: float,
    capacity: int,
    arena: Arena = Arena(),
    buffer: SampleBuffer | None = None,
) -> SampleBuffer:
    """Drive one robot through random waypoints for `steps` steps and keep its labelled samples
    (in `buffer` if given, else a new one of `capacity`)."""
    rng = np.random.default_rng(seed)
    low, high = np.array([arena.x_min, arena.y_min]) + 0.2, np.array([arena.x_max, arena.y_max]) - 0.2
    start = rng.uniform(low, high)
    x0 = model.state_from_output(start, rng.uniform(-np.pi, np.pi))
    world = World(["collector"], [model], [x0], regions)
    buffer = SampleBuffer.for_kind(model.kind, capacity) if buffer is None else buffer
    for x, res in waypoint_drive(model, world, low, high, rng, dt, steps, keep_in=arena):
        buffer.add(x, residual_label(model, x, res.u_applied[0], res.xdot[0]))
    return buffer


def train_team(
    ids: Sequence[str],
    models: Sequence[RobotModel],
    regions: Sequence[DisturbanceRegion],
    *,
    steps: int,
    seed: int,
    dt: float,
    capacity: int,
    k_c: float,
    d_max: float,
    share: str = "robot",
) -> dict[str, DisturbanceGP]:
    """{robot id: fitted DisturbanceGP}, one collection drive per robot (seed + index).

    share="robot": one model per robot from its own drive; "kind": one per kind from the
    drives of all its robots (one buffer of `capacity`), the same object for each of them.
    """
    names = [rid if share == "robot" else model.kind for rid, model in zip(ids, models)]
    buffers: dict[str, SampleBuffer] = {}
    kinds: dict[str, str] = {}
    for k, (name, model) in enumerate(zip(names, models)):
        buffers[name] = collect_samples(model, regions, steps, seed + 1000 * k, dt, capacity, buffer=buffers.get(name))
        kinds[name] = model.kind
    fitted = {
        name: DisturbanceGP(GPConfig(kind=kinds[name], k_c=k_c, d_max=d_max, random_state=seed)).fit(buf.X, buf.Y)
        for name, buf in buffers.items()
    }
    return {rid: fitted[name] for rid, name in zip(ids, names)}


def save_bundle(models: Mapping[str, DisturbanceGP], path: str | os.PathLike[str]) -> None:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    arrays = {f"robot:{rid}": np.frombuffer(model_to_bytes(m), dtype=np.uint8) for rid, m in models.items()}
    arrays["meta"] = np.frombuffer(json.dumps({"version": BUNDLE_VERSION, "robots": list(models)}).encode(), np.uint8)
    # a temporary file of this process's own (two processes training the same model at once must not
    # write into one file), renamed into place: atomic, so a crashed run never leaves half a cache entry
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=path.name + ".", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as fh:
            np.savez(fh, **arrays)  # type: ignore[arg-type]  # numpy types **kwds as allow_pickle
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def load_bundle(path: str | os.PathLike[str]) -> dict[str, DisturbanceGP]:
    """{robot id: DisturbanceGP}; ValueError naming the problem for a bad file."""
    try:
        with np.load(path, allow_pickle=False) as data:
            meta = json.loads(bytes(data["meta"]).decode())
            if meta.get("version") != BUNDLE_VERSION:
                raise ValueError(f"{path}: bundle version {meta.get('version')}, expected {BUNDLE_VERSION}")
            return {
                rid: model_from_bytes(bytes(data[f"robot:{rid}"]), source=f"{path}:{rid}") for rid in meta["robots"]
            }
    except (KeyError, json.JSONDecodeError, OSError, EOFError) as exc:
        if isinstance(exc, FileNotFoundError):
            raise
        raise ValueError(f"{path}: not a disturbance-model bundle ({exc})") from exc


def cache_dir() -> Path:
    return Path(os.environ.get("MRTA_CACHE", Path.home() / ".cache" / "mrta"))


def team_models(
    ids: Sequence[str],
    models: Sequence[RobotModel],
    regions: Sequence[DisturbanceRegion],
    *,
    steps: int,
    seed: int,
    dt: float,
    capacity: int,
    k_c: float,
    d_max: float,
    share: str = "robot",
    cache: bool = True,
) -> dict[str, DisturbanceGP]:
    """train_team, cached on disk by everything that determines the result."""
    spec = {
        "v": BUNDLE_VERSION,
        "ids": list(ids),
        "kinds": [m.kind for m in models],
        "regions": [repr(r) for r in regions],
        "steps": steps,
        "seed": seed,
        "dt": dt,
        "capacity": capacity,
        "k_c": k_c,
        "d_max": d_max,
    }
    if share != "robot":  # the per-robot key stays as it was: existing caches stay valid
        spec["share"] = share
    key = json.dumps(spec, sort_keys=True)
    path = cache_dir() / "models" / (hashlib.sha256(key.encode()).hexdigest()[:16] + ".npz")
    if cache and path.exists():
        try:
            return load_bundle(path)
        except ValueError:
            pass  # a damaged cache entry is rebuilt
    trained = train_team(
        ids, models, regions, steps=steps, seed=seed, dt=dt, capacity=capacity, k_c=k_c, d_max=d_max, share=share
    )
    if cache:
        save_bundle(trained, path)
    return trained
