"""A scenario's timeline: `[[events]]` that change the mission at given times (docs/missions.md sec. 2).

    [[events]]
    at = 20.0                                   # s of simulated time (lock-step), of the allocator's clock (real time)
    add_task = { id = "t5", goal = [0.0, 0.0], pi_star = 0.2 }   # the keys of a [[tasks]] entry
    # or: update_task = { id = "t2", goal = [-1.0, 0.2] }, cancel_task = "t3", remove_robot = "r4"

An event is applied before the first step whose time is at or after `at` (step k = ceil(at / dt)), by the
embedded run and the allocator process alike (`Timeline.take`), so both solve the same steps. The whole
timeline is checked when the scenario is read, in time order, through the same validation as a live
operation (allocator/mission.py): an event that would be refused is a ScenarioError naming its key.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from mrta import validate
from mrta.allocator.mission import Mission, MissionError, parse_task

OPS = ("add_task", "update_task", "cancel_task", "remove_robot")
MAX_EVENTS = 1024


@dataclass(frozen=True)
class EventSpec:
    at: float  # s
    op: str  # one of OPS
    value: object  # add_task / update_task: the table (a dict); cancel_task / remove_robot: an id

    def step(self, dt: float) -> int:
        """The step before which it is applied: the first k with k dt >= at."""
        return max(0, math.ceil(self.at / dt - 1e-9))


def parse_events(raw, tasks, robot_ids, duration: float) -> tuple:
    """[[events]] -> EventSpecs in time order (stable); validate.Invalid naming `events[k].<key>`."""
    if not isinstance(raw, list) or not all(isinstance(e, dict) for e in raw):
        raise validate.Invalid(validate.BAD_FIELD, "events: expected an array of tables ([[events]])")
    if len(raw) > MAX_EVENTS:
        raise validate.Invalid(validate.BAD_SHAPE, f"events: at most {MAX_EVENTS}, got {len(raw)}")
    out = []
    for k, e in enumerate(raw):
        where = f"events[{k}]."
        validate.known_keys(e, {"at", *OPS}, where)
        at = float(validate.number(validate.required(e, "at", where), where + "at", nonneg=True, hi=duration))
        ops = [op for op in OPS if op in e]
        if len(ops) != 1:
            raise validate.Invalid(
                validate.MISSING_FIELD if not ops else validate.EXTRA_FIELD,
                f"{where}{ops[1] if ops else 'add_task'}: an event is exactly one of {', '.join(OPS)}",
            )
        op, value = ops[0], e[ops[0]]
        if op in ("cancel_task", "remove_robot"):
            value = validate.identifier(value, where + op)
        elif not isinstance(value, dict):
            raise validate.Invalid(validate.BAD_FIELD, f"{where}{op}: expected a table {{ id = ..., ... }}")
        out.append((k, EventSpec(at, op, value)))
    out.sort(key=lambda ke: ke[1].at)
    _dry_run(out, tasks, robot_ids)
    return tuple(ev for _, ev in out)


def _dry_run(events, tasks, robot_ids) -> None:
    """Every event through a Mission in time order (tasks done by their rules cannot be foreseen)."""
    mission = Mission(tasks)
    robots = set(robot_ids)
    for k, ev in events:
        where = f"events[{k}].{ev.op}"
        try:
            if ev.op == "add_task":
                mission.add(parse_task(ev.value, where + ".", default_pi=1.0), ev.at)
            elif ev.op == "update_task":
                tid = validate.identifier(validate.required(ev.value, "id", where + "."), where + ".id")
                mission.update(tid, {key: v for key, v in ev.value.items() if key != "id"})
            elif ev.op == "cancel_task":
                mission.cancel(ev.value, ev.at)
            elif ev.value not in robots:
                raise validate.Invalid(validate.OUT_OF_RANGE, f"{where}: {ev.value!r} is not a robot of the team")
            elif len(robots) == 1:
                raise validate.Invalid(validate.OUT_OF_RANGE, f"{where}: {ev.value!r} is the last robot")
            else:
                robots.discard(ev.value)
        except MissionError as exc:
            raise validate.Invalid(validate.OUT_OF_RANGE, f"{where}: {exc} ({exc.reason})") from None


class Timeline:
    """The events not applied yet; `take(t, allocator)` applies those due by time t (s)."""

    def __init__(self, events, dt: float):
        self.pending = list(events)
        self.dt = dt
        self.applied: list = []  # (t, op, id): what happened, for summary.json
        self.refused: list = []  # (t, op, id, reason): e.g. an update of a task done by its rule meanwhile

    def take(self, t: float, allocator) -> list:
        """Apply the task events due at t (at <= t, to a billionth of a step) to `allocator`; the robot ids to
        remove from this step on."""
        due = [ev for ev in self.pending if ev.at <= t + 1e-9 * self.dt]
        if not due:
            return []
        self.pending = [ev for ev in self.pending if ev not in due]
        removed = []
        for ev in due:
            name = ev.value if isinstance(ev.value, str) else str(ev.value.get("id", ""))
            try:
                if ev.op == "add_task":
                    allocator.add_task_table(ev.value, t)
                elif ev.op == "update_task":
                    allocator.update_task(name, **{k: v for k, v in ev.value.items() if k != "id"})
                elif ev.op == "cancel_task":
                    allocator.cancel_task(name, t)
                else:
                    removed.append(name)
                self.applied.append((t, ev.op, name))
            except MissionError as exc:
                self.refused.append((t, ev.op, name, exc.reason))
        return removed
