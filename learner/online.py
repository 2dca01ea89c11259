"""Online disturbance learning: one bounded buffer and one GP set per robot (or per robot kind), refit as data arrives.

The paper learns the GPs a priori and names learning them while the team works as future work; this is
that. Pure logic, no I/O, no threads, no clocks: the learner process (learner/node/) owns the transport,
the timer and the training thread. Models are shared per robot (`share="robot"`, the default) or per
kind (`share="kind"`: fed by every robot of that kind); `plan`, `needs_refit`, `swap` and FitJob speak
model keys (the robot id or the kind), `add`, `psi` and `model` robot ids. Per model: samples become
labels y = xdot - f(x) - g(x) u in a SampleBuffer (mrta.learner.dataset, bounded by `capacity`); a model
slot (DisturbanceGP, version), an immutable tuple replaced in one assignment, so a reader on another
thread sees the old model or the new one (version 0: zero disturbance, the robust rows are the baseline
ones); and a refit schedule (`refit_samples` new stored samples; hyperparameters re-optimised only now and
then, the other refits only rebuild the posterior). `plan` snapshots the data, `FitJob.run` fits (pure),
`swap` installs; mrta.learner.refit runs the fits on a thread or a step schedule. Deterministic given the
sequence of add/refit/swap calls.
"""

from __future__ import annotations

import time
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import ArrayLike

from mrta.learner.dataset import SampleBuffer, residual_label
from mrta.learner.gp import DisturbanceGP, GPConfig
from mrta.sim.kinds import ROBOT_KINDS, RobotModel, robot_kind, wrap_heading


def interval_start(kind: str, x: ArrayLike, xdot: ArrayLike, dt: float) -> np.ndarray:
    """The state at which the input was applied, from the state x at the end of the interval.

    A RobotState carries the state *after* the step, with the xdot measured and the u
    applied over it; the label belongs to the state where u acted (as in the a-priori
    collection drive, mrta.learner.apriori.collect_samples), one step earlier. Pairing it
    with the later state instead errs by g(x) u rotated by the step's turn: at
    v = 0.2 m/s and omega*dt = 0.1 rad that is 0.02 m/s, the size of the slope itself.
    x_start = x - dt * xdot, heading wrapped (xdot carries the wrapped turn rate).
    """
    x = np.asarray(x, dtype=float)
    start: np.ndarray = wrap_heading(robot_kind(kind), x - dt * np.asarray(xdot, dtype=float))
    return start


class PsiEstimate(NamedTuple):
    vertices: np.ndarray  # (2^n, n) corners of the clipped box
    model_version: int  # 0: untrained (zero disturbance)
    n_samples: int  # training samples behind the model


SHARES = ("robot", "kind")  # one model per robot, or one per robot kind


@dataclass(frozen=True)
class FitJob:
    """One model's refit: everything the fit needs, snapshotted. Picklable."""

    key: str  # the model: a robot id (share="robot") or a kind name (share="kind")
    base: DisturbanceGP  # the model whose theta is kept or warm-starts the optimiser
    X: np.ndarray
    Y: np.ndarray
    optimize: bool

    @property
    def n_samples(self) -> int:
        return int(self.X.shape[0])

    def run(self) -> DisturbanceGP:
        return self.base.fit(self.X, self.Y, optimize=self.optimize)


@dataclass
class _Model:
    kind: str
    nominal: RobotModel
    buffer: SampleBuffer
    slot: tuple[DisturbanceGP, int]  # (model, version): replaced whole, never mutated
    pending: int = 0  # stored samples since the last planned fit
    refits: int = 0
    optimized_at: int | None = None  # n_samples of the last optimising fit
    refits_since_opt: int = 0
    rejected: int = 0  # samples refused (non-finite or implausible labels/states)
    last_fit: dict[str, Any] | None = None


class OnlineLearner:
    """Bounded online GP learning for a team: {robot id: kind} in, Psi out.

    kinds: {robot id: robot kind} ("unicycle", "single_integrator");
    k_c, d_max: the box (GPConfig); capacity: samples kept per model (fit cost O(capacity^3),
    prediction O(capacity^2)); refit_samples: new stored samples that make a refit due;
    optimize_every: re-optimise the hyperparameters at least every this many refits (and
    whenever the data has doubled since the last optimisation, so early guesses do not
    stick); min_optimize_samples: below this, fits keep the config's initial theta (an
    optimiser on a handful of points returns nonsense); max_label, max_state: samples whose
    |label|_inf (state units per s) or |x|_inf exceed these are rejected as implausible
    (one corrupt sample must not poison a model); seed: the optimiser's restarts;
    share: "robot" (one model per robot) or "kind" (one per robot kind, fed by all its robots).
    """

    def __init__(
        self,
        kinds: Mapping[str, str],
        k_c: float = 2.0,
        d_max: float = 0.10,
        capacity: int = 200,
        *,
        refit_samples: int = 25,
        optimize_every: int = 5,
        min_optimize_samples: int = 20,
        max_label: float = 5.0,
        max_state: float = 1e3,
        seed: int = 0,
        share: str = "robot",
    ):
        if refit_samples < 1 or optimize_every < 1 or min_optimize_samples < 1:
            raise ValueError("refit_samples, optimize_every and min_optimize_samples must be >= 1")
        if not (max_label > 0 and max_state > 0):
            raise ValueError("max_label and max_state must be > 0")
        if share not in SHARES:
            raise ValueError(f"share must be one of {SHARES}, got {share!r}")
        self.share = share
        self.capacity = int(capacity)
        self.refit_samples = int(refit_samples)
        self.optimize_every = int(optimize_every)
        self.min_optimize_samples = int(min_optimize_samples)
        self.max_label, self.max_state = float(max_label), float(max_state)
        self._key: dict[str, str] = {}  # robot id -> model key
        self._models: dict[str, _Model] = {}
        for rid, kind in kinds.items():
            if kind not in ROBOT_KINDS:
                raise ValueError(f"robot {rid!r}: unknown kind {kind!r}; expected one of {sorted(ROBOT_KINDS)}")
            key = rid if share == "robot" else kind
            self._key[rid] = key
            if key not in self._models:
                cfg = GPConfig(kind=kind, k_c=k_c, d_max=d_max, random_state=seed)
                self._models[key] = _Model(
                    kind, ROBOT_KINDS[kind](), SampleBuffer.for_kind(kind, self.capacity), (DisturbanceGP(cfg), 0)
                )

    # -- data ------------------------------------------------------------------------
    @property
    def robots(self) -> list[str]:
        """The robot ids, in the order given."""
        return list(self._key)

    @property
    def keys(self) -> list[str]:
        """The models' keys: robot ids (share="robot") or kind names (share="kind")."""
        return list(self._models)

    def key_of(self, robot: str) -> str:
        """The key of the model that serves `robot` (KeyError for an unknown robot)."""
        try:
            return self._key[robot]
        except KeyError:
            raise KeyError(f"unknown robot {robot!r}") from None

    def _get(self, robot: str) -> _Model:
        return self._models[self.key_of(robot)]

    def _get_key(self, key: str) -> _Model:
        try:
            return self._models[key]
        except KeyError:
            raise KeyError(f"unknown model {key!r} (models: {', '.join(self._models)})") from None

    def add(self, robot: str, x: ArrayLike, u: ArrayLike, xdot: ArrayLike) -> bool:
        """One sample: x the state where input u acted, xdot the measured derivative there.

        Returns True if the buffer stored it (False: redundant, or rejected as implausible).
        Raises KeyError for an unknown robot, ValueError for wrong shapes.
        """
        r = self._get(robot)
        n = r.nominal.n_state
        x, u, xdot = (np.asarray(a, dtype=float) for a in (x, u, xdot))
        if x.shape != (n,) or xdot.shape != (n,) or u.shape != (2,):
            raise ValueError(
                f"robot {robot!r} ({r.kind}): need x, xdot of shape ({n},) and u of shape (2,), "
                f"got {x.shape}, {xdot.shape}, {u.shape}"
            )
        with np.errstate(all="ignore"):
            y = residual_label(r.nominal, x, u, xdot)
        if not (
            np.isfinite(y).all()
            and np.isfinite(x).all()
            and np.abs(y).max() <= self.max_label
            and np.abs(x).max() <= self.max_state
        ):
            r.rejected += 1
            return False
        stored = r.buffer.add(x, y)
        r.pending += stored
        return stored

    def add_measured(self, robot: str, x: ArrayLike, u: ArrayLike, xdot: ArrayLike, dt: float) -> bool:
        """One sample from a robot's measurement: x the state at the END of an interval of dt seconds
        over which u was applied and xdot measured (what a RobotState carries). See interval_start."""
        return self.add(robot, interval_start(self._get(robot).kind, x, xdot, dt), u, xdot)

    # -- prediction ------------------------------------------------------------------
    def model(self, robot: str) -> tuple[DisturbanceGP, int]:
        """(current model of `robot`, its version): one atomic read, safe from any thread."""
        return self._get(robot).slot

    def psi(self, robot: str, x: ArrayLike) -> PsiEstimate:
        """Psi(x) from the robot's current model (zero until its first fit)."""
        model, version = self._get(robot).slot
        return PsiEstimate(model.psi(x), version, model.n_samples)

    # -- refits ----------------------------------------------------------------------
    def needs_refit(self, min_new: int | None = None) -> list[str]:
        """Model keys with at least `min_new` (default refit_samples) new stored samples since their last fit."""
        k = self.refit_samples if min_new is None else max(1, int(min_new))
        return [key for key, r in self._models.items() if r.pending >= k]

    def _optimize(self, r: _Model, n: int) -> bool:
        if n < self.min_optimize_samples:
            return False
        if r.optimized_at is None:
            return True
        return r.refits_since_opt + 1 >= self.optimize_every or n >= 2 * r.optimized_at

    def plan(self, keys: str | Iterable[str] | None = None) -> list[FitJob]:
        """Snapshot the data of the models `keys` (default: all with new samples) into fit jobs.

        Books the refit (pending samples cleared, the optimisation schedule advanced):
        call `swap` with the jobs' results. Models without data get no job.
        """
        if keys is None:
            keys = self.needs_refit(1)
        elif isinstance(keys, str):
            keys = [keys]
        jobs = []
        for key in keys:
            r = self._get_key(key)
            n = len(r.buffer)
            if n == 0:
                continue
            opt = self._optimize(r, n)
            jobs.append(FitJob(key, r.slot[0], r.buffer.X, r.buffer.Y, opt))
            r.pending = 0
            r.refits += 1
            if opt:
                r.optimized_at, r.refits_since_opt = n, 0
            else:
                r.refits_since_opt += 1
        return jobs

    def refit(self, keys: str | Iterable[str] | None = None) -> dict[str, DisturbanceGP]:
        """Fit the models `keys` (default: all with new samples) now; returns {key: new model}, not installed."""
        out = {}
        for job in self.plan(keys):
            t0 = time.perf_counter()
            out[job.key] = job.run()
            self.record_fit(job, time.perf_counter() - t0)
        return out

    def record_fit(self, job: FitJob, seconds: float) -> None:
        """Note a job's fit time (`seconds`, wall) for stats() (callers that run jobs themselves)."""
        self._get_key(job.key).last_fit = {
            "n_samples": job.n_samples,
            "optimize": job.optimize,
            "seconds": float(seconds),
        }

    def swap(self, models: Mapping[str, DisturbanceGP]) -> None:
        """Install new models {key: model} atomically, one at a time; each gets version + 1."""
        for key, model in models.items():
            r = self._get_key(key)
            if not isinstance(model, DisturbanceGP) or model.config.kind != r.kind:
                raise ValueError(f"model {key!r}: not a {r.kind} DisturbanceGP")
            r.slot = (model, r.slot[1] + 1)

    def stats(self) -> dict[str, Any]:
        """Per robot: its model's key, buffer size, samples offered/stored/rejected, pending, version, refits,
        last fit (robots sharing a model show the same figures)."""
        out = {}
        for rid, key in self._key.items():
            r = self._models[key]
            out[rid] = {
                "kind": r.kind,
                "model": key,
                "buffer": len(r.buffer),
                "capacity": r.buffer.capacity,
                "offered": r.buffer.n_offered,
                "rejected": r.rejected,
                "pending": r.pending,
                "spacing": r.buffer.spacing,
                "model_version": r.slot[1],
                "model_samples": r.slot[0].n_samples,
                "refits": r.refits,
                "last_fit": r.last_fit,
            }
        return out
