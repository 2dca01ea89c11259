"""Scripted faults in `mrta launch`: the launcher's own watch on the network, and the thread that performs them.

`Watch` is a zenoh client session of the launcher (to the team's router, like
any node) that stamps what it receives with its monotonic clock: robot states,
allocations, psi. It also gives the run's clock: run time 0 is the allocator's
first step (its first allocation's receipt minus the allocation's own t).

`FaultRunner` performs the faults (mrta/config/faults.py) on the launcher's
children (mrta/launch/supervisor.py): at run time t in real time, at the first
allocation of step round(t / dt) or later in lock-step. `kill` is SIGKILL to the
child's process group; `stop` is SIGSTOP, then SIGCONT `duration` seconds
(wall clock) later; `restart` is SIGKILL, then the same command again, not
awaited (the others go on). The figures come from mrta/launch/fault_report.py.
"""

from __future__ import annotations

import logging
import signal
import threading
import time

from mrta.launch.fault_report import Observed, fault_figures, merge_stats

log = logging.getLogger("mrta.launch")

SETTLE = 3.0  # s the launcher keeps watching after a kill that ends the run (the allocator's, the router's)


def child_name(process: str) -> str:
    """The launcher's child for a fault's `process` (a robot id is the child "agent <id>")."""
    return process if process in ("allocator", "learner", "router") else f"agent {process}"


class Watch:
    """The launcher's own subscriber: states, allocations and psi, stamped at receipt (monotonic).

    `config_file`: a zenoh config to start from (with `--secure DIR`, the `viewer` identity's)."""

    def __init__(self, endpoints: list, team: str, robot_ids: list, realtime: bool, config_file: str | None = None):
        import zenoh

        from mrta.wire import Allocation, DropCounter, Keys, Psi, RobotState
        from mrta.wire.session import zenoh_config

        self.lock = threading.Lock()
        self.obs = Observed(states={r: [] for r in robot_ids})
        self.step = -1  # the newest allocation's step (lock-step)
        self.t0: float | None = None  # monotonic time of the run's t = 0
        self.realtime = realtime
        self.drops = DropCounter()
        known = set(robot_ids)
        self.session = zenoh.open(zenoh_config("client", endpoints, config_file=config_file))
        keys = Keys(team)

        def on_state(sample):
            rx = time.monotonic()
            m = self.drops.decode_sample(sample, RobotState, topic="state", known_robots=known)
            if m is not None:
                with self.lock:
                    self.obs.states[m.robot].append((rx, m.t, any(m.u)))

        def on_alloc(sample):
            rx = time.monotonic()
            m = self.drops.decode_sample(sample, Allocation, topic="allocation")
            if m is not None:
                with self.lock:
                    if self.t0 is None:
                        self.t0 = rx - m.t if realtime else rx
                    self.step = max(self.step, m.step)
                    self.obs.allocs.append((rx, tuple(m.robots), tuple(m.top)))

        def on_psi(sample):
            rx = time.monotonic()
            if self.drops.decode_sample(sample, Psi, topic="psi", known_robots=known) is not None:
                with self.lock:
                    self.obs.psi.append(rx)

        self.session.declare_subscriber(keys.all_states, on_state)
        self.session.declare_subscriber(keys.allocation, on_alloc)
        self.session.declare_subscriber(keys.all_psi, on_psi)

    def snapshot(self) -> Observed:
        with self.lock:
            return Observed({r: list(v) for r, v in self.obs.states.items()}, list(self.obs.allocs), list(self.obs.psi))

    def close(self) -> None:
        self.session.close()


class FaultRunner(threading.Thread):
    """Performs the faults on `children` (name -> Child, shared with the launcher; a restart replaces the entry)."""

    def __init__(self, faults, children: dict, lock: threading.Lock, watch: Watch, dt: float, stop: threading.Event):
        super().__init__(name="faults", daemon=True)
        self.faults, self.children, self.lock, self.watch, self.dt = faults, children, lock, watch, dt
        self.stop = stop  # the launcher's (Ctrl-C)
        self.halt = threading.Event()  # the run is over
        self.at: list = [None] * len(faults)  # monotonic time each fault was performed
        self.end: list = [None] * len(faults)  # ... and was over (SIGCONT of a stop)
        self.lives: list = []  # every Child a fault replaced (their exit stats count too)
        self.new_life: dict = {}  # fault index -> the Child a restart started
        self.ended_run_at: float | None = None  # a kill of the allocator or the router: the run ends SETTLE s later
        self.done = threading.Event()

    def _due(self, t: float) -> bool:
        w = self.watch
        if w.t0 is None:
            return False
        if w.realtime:
            return time.monotonic() >= w.t0 + t
        return w.step >= int(round(t / self.dt))

    def run(self) -> None:
        ops = sorted([(f.t, 0, i) for i, f in enumerate(self.faults)], key=lambda o: o[0])
        pending: list = []  # (monotonic time, fault index): the SIGCONTs
        try:
            while (ops or pending) and not (self.stop.is_set() or self.halt.is_set()):
                now = time.monotonic()
                for item in [p for p in pending if p[0] <= now]:
                    pending.remove(item)
                    self._signal(self.faults[item[1]].process, signal.SIGCONT)
                    self.end[item[1]] = time.monotonic()
                    log.info("fault: %s: continued", self.faults[item[1]].label())
                while ops and self._due(ops[0][0]):
                    _, _, i = ops.pop(0)
                    self._perform(i, pending)
                self.halt.wait(0.002)
        finally:
            for _, i in pending:  # interrupted: never leave a process stopped
                self._signal(self.faults[i].process, signal.SIGCONT)
            self.done.set()

    def _signal(self, process: str, sig: int) -> None:
        with self.lock:
            child = self.children.get(child_name(process))
        if child is not None:
            child.send(sig)

    def _perform(self, i: int, pending: list) -> None:
        f = self.faults[i]
        name = child_name(f.process)
        with self.lock:  # the launcher's loop sees the children before or after, never half-way
            child = self.children.get(name)
            if child is None:
                log.warning("fault: %s: no such process here: skipped", f.label())
                return
            self.at[i] = time.monotonic()
            if f.action == "kill":
                child.send(signal.SIGKILL)
                self.end[i] = self.at[i]
                if f.process in ("allocator", "router"):
                    self.ended_run_at = self.at[i]
            elif f.action == "stop":
                child.send(signal.SIGSTOP)
                pending.append((self.at[i] + f.duration, i))
            else:
                self.children[name] = self.new_life[i] = child.respawn()
                self.lives.append(child)
                self.end[i] = self.at[i]
                if f.process in ("allocator", "router"):
                    self.ended_run_at = None  # back: the run goes on
        log.info("fault: %s", f.label())

    def killed(self, name: str) -> bool:
        """True if a fault killed this child for good (no restart after it)."""
        last = None
        for f, at in zip(self.faults, self.at):
            if at is not None and child_name(f.process) == name and f.action in ("kill", "restart"):
                last = f.action
        return last == "kill"

    def report(self, robot_ids: list, stats: list, realtime: bool) -> list:
        """Every fault's figures (fault_report.fault_figures); `stats`: every agent life's exit stats."""
        obs = self.watch.snapshot()
        merged = merge_stats(stats)
        horizon = time.monotonic()
        rows, gone = [], set()
        for i, f in enumerate(self.faults):
            later = [a for a in self.at[i + 1 :] if a is not None]
            expected = [r for r in robot_ids if r not in gone and r != f.process]
            new = self.new_life.get(i)
            row = fault_figures(
                f,
                self.at[i],
                self.end[i],
                later[0] if later else horizon,
                obs,
                merged,
                expected,
                realtime,
                fresh_from=None if new is None else new.ready_at,
            )
            t0 = self.watch.t0
            row["at"] = None if self.at[i] is None or t0 is None else self.at[i] - t0  # run time performed
            rows.append(row)
            if f.action == "kill" and f.process in robot_ids and self.at[i] is not None:
                gone.add(f.process)
        return rows
