"""Scripted faults (`[[faults]]`): what `mrta launch` does to which process, and when; validated.

    [[faults]]
    t = 4.0                 # s of run time (lock-step: at step round(t / dt))
    process = "allocator"   # a robot id, "allocator", "learner" or "router"
    action = "stop"         # "kill" (kill -9), "stop" (SIGSTOP, SIGCONT after `duration`), "restart"
    duration = 2.0          # s, only for "stop"

The tables live in a scenario file or in a file of their own (`mrta launch
--faults FILE`, the same tables and nothing else). A bad table is rejected with
its key named (`faults[1].process: ...`), before any process starts. The
launcher performs them (mrta/launch/faults.py); docs/faults.md says what is
measured.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from mrta import validate
from mrta.config.files import ScenarioError, read_toml
from mrta.flags import MAX_SECONDS

FAULT_DIR = Path(__file__).resolve().parent / "fault_plans"  # package data (deploy/faults links here)
ACTIONS = ("kill", "stop", "restart")
ROLES = ("allocator", "learner", "router")  # the processes a fault may name besides the robots


@dataclass(frozen=True)
class FaultSpec:
    t: float  # s of run time from the allocator's first step
    process: str  # a robot id, or one of ROLES
    action: str  # one of ACTIONS
    duration: float = 0.0  # s, "stop" only: SIGCONT after this long

    @property
    def end(self) -> float:
        """Run time at which the fault is over (the SIGCONT of a stop; the kill itself otherwise)."""
        return self.t + self.duration

    def label(self) -> str:
        what = f"stop {self.duration:g} s" if self.action == "stop" else self.action
        return f"{self.process} {what} at {self.t:g} s"


def parse_faults(tables, robot_ids, run_time: float | None = None, where: str = "") -> tuple:
    """The `[[faults]]` array of tables -> FaultSpecs sorted by t; validate.Invalid naming the key.

    `robot_ids`: the processes a fault may name besides ROLES; `run_time` (s), when given:
    every fault must fall inside the run. (Files: mrta.config.scenario.load_faults.)
    """

    def bad(detail: str):
        return validate.Invalid(validate.OUT_OF_RANGE, detail)

    if not isinstance(tables, list) or not all(isinstance(t, dict) for t in tables):
        raise validate.Invalid(validate.BAD_FIELD, f"{where}faults: expected an array of tables ([[faults]])")
    names = list(robot_ids) + list(ROLES)
    out = []
    for k, f in enumerate(tables):
        at = f"{where}faults[{k}]."
        validate.known_keys(f, {"t", "process", "action", "duration"}, at)
        t = validate.number(validate.required(f, "t", at), at + "t", nonneg=True, hi=MAX_SECONDS)
        if run_time is not None and t >= run_time:
            raise bad(f"{at}t: {t:g} s is not inside the run ({run_time:g} s)")
        process = validate.text(validate.required(f, "process", at), at + "process")
        if process not in names:  # a scenario's own ids and fixed words: safe to echo
            raise bad(f"{at}process: not one of {', '.join(names)}")
        action = validate.choice(validate.required(f, "action", at), at + "action", ACTIONS)
        if action == "stop":
            # a stop ends inside the run's time: a longer one would hold the launch (lock-step: for ever)
            longest = MAX_SECONDS if run_time is None else run_time
            duration = validate.number(validate.required(f, "duration", at), at + "duration", positive=True, hi=longest)
        elif "duration" in f:
            raise validate.Invalid(
                validate.EXTRA_FIELD, f'{at}duration: only a "stop" lasts (this fault is a {action})'
            )
        else:
            duration = 0.0
        out.append(FaultSpec(float(t), process, action, float(duration)))
    out.sort(key=lambda s: s.t)
    for a, b in zip(out, out[1:]):
        if a.process == b.process and a.action == "stop" and b.t < a.end:
            raise bad(
                f"{where}faults: {b.label()} falls inside {a.label()} (a stopped process "
                f"can be faulted again once it is continued)"
            )
    return tuple(out)


def load_faults(path: str, robot_ids, run_time: float | None = None) -> tuple:
    """A TOML file holding only `[[faults]]` tables (a path, or a bare name in mrta/config/fault_plans/) ->
    FaultSpecs (mrta/config/faults.py); ScenarioError naming the file and the key."""
    p = Path(path)
    if not p.exists() and (FAULT_DIR / f"{path.removesuffix('.toml')}.toml").exists():
        p = FAULT_DIR / f"{path.removesuffix('.toml')}.toml"
    data = read_toml(p)
    try:
        validate.known_keys(data, {"faults"}, "")
        return parse_faults(validate.required(data, "faults", ""), robot_ids, run_time)
    except validate.Invalid as exc:
        raise ScenarioError(f"{p}: {exc}") from None
