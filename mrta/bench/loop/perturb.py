"""The loop benchmark's perturbations (issue 8): a flood of replayed states on one key, and a stalled subscriber.

- flood: this process replays copies of one robot's newest genuine state on its key, paced at up to
  FLOOD_RATE messages per second for the whole run (every receiver drops them as `old` before decoding: copies
  spend none of the key's budget);
- member_flood: the same rate of distinct states on that key (new seqs, as a flooding member would send):
  no copies, so each receiver's budget for the key (docs/protocol.md sec. 4.3) is what drops them undecoded;
- info_flood: the same rate on that robot's info key, two models in turn (each a change of its body, which the
  allocator logs: once per few seconds, mrta.wire.bounds.RateLog);
- stall: a child process subscribed to mrta/<team>/** (what a recorder does) is SIGSTOPped for the whole
  run: it stops reading, its link's queue fills; nothing may wait for it (docs/protocol.md sec. 6).
"""

from __future__ import annotations

import signal
import sys
import threading
import time

FLOOD_RATE = 20_000.0  # messages per second (issue 8)
CASES = ("flood", "member_flood", "info_flood", "stall")

# a recorder of mrta/<team>/** that reads nothing: argv = endpoint, key expression
SUBSCRIBER_SCRIPT = """
import sys, threading, zenoh
from mrta.wire.session import zenoh_config
s = zenoh.open(zenoh_config("client", [sys.argv[1]]))
s.declare_subscriber(sys.argv[2], lambda sample: None)
print("subscriber ready", flush=True)
threading.Event().wait()
"""


class Flood:
    """Replays the newest state of `robot` on its key at up to `rate` per second, in a thread of this process."""

    def __init__(
        self, endpoint: str, team: str, robot: str, rate: float = FLOOD_RATE, distinct: bool = False, info: bool = False
    ):
        import zenoh

        from mrta.wire import Keys
        from mrta.wire.session import zenoh_config

        self.keys, self.robot, self.rate, self.distinct, self.info = Keys(team), robot, rate, distinct, info
        self.session = zenoh.open(zenoh_config("client", [endpoint]))
        self.newest: bytes | None = None
        self.session.declare_subscriber(self.keys.state(robot), self._on)
        self.sent = 0
        self.t0 = self.t1 = None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="flood", daemon=True)
        self._thread.start()

    def _on(self, sample) -> None:
        if self.newest is None or self.t0 is None:  # one genuine state, then the flood replays it
            self.newest = sample.payload.to_bytes()

    def _run(self) -> None:
        pub = self.session.declare_publisher((self.keys.info if self.info else self.keys.state)(self.robot))
        while self.newest is None and not self._stop.wait(0.01):
            pass
        payloads = (
            self._models(self.newest) if self.info else self._distinct(self.newest) if self.distinct else [self.newest]
        )
        self.t0 = time.monotonic()
        batch = 100
        while not self._stop.is_set():
            for k in range(batch):
                pub.put(payloads[(self.sent + k) % len(payloads)])
            self.sent += batch
            ahead = self.t0 + self.sent / self.rate - time.monotonic()
            if ahead > 0:
                self._stop.wait(ahead)
        self.t1 = time.monotonic()

    @staticmethod
    def _distinct(payload: bytes, n: int = 4096) -> list:
        """n copies of the state with seqs ahead of it: no two alike (encoded before the flood starts)."""
        from dataclasses import replace

        from mrta.wire import RobotState, decode, encode

        st = decode(payload, RobotState)
        return [encode(replace(st, seq=st.seq + 100 + k)) for k in range(n)]

    @staticmethod
    def _models(payload: bytes) -> list:
        """Two robot_info of the state's robot, its kind's model with two top speeds, in turn."""
        from mrta.sim.kinds import make_model
        from mrta.wire import RobotInfo, RobotState, decode, encode

        st = decode(payload, RobotState)
        v = make_model(st.kind, {}).input_limits[0]
        return [encode(RobotInfo(st.robot, st.kind, ("v_max",), (f * v,))) for f in (0.5, 0.9)]

    def close(self) -> dict:
        self._stop.set()
        self._thread.join(5)
        self.session.close()
        span = (self.t1 or time.monotonic()) - (self.t0 or time.monotonic())
        return {"flood_sent": self.sent, "flood_rate_per_s": self.sent / span if span > 0 else 0.0}


class StalledSubscriber:
    """A child process subscribed to mrta/<team>/**, SIGSTOPped until close()."""

    def __init__(self, endpoint: str, team: str, env: dict, logdir):
        from mrta.launch.supervisor import Child
        from mrta.wire import Keys

        self.child = Child(
            "stalled-subscriber",
            [sys.executable, "-c", SUBSCRIBER_SCRIPT, endpoint, Keys(team).everything],
            env,
            echo=False,
            stderr=logdir / "stalled-subscriber.log",
        )
        self.child.wait_ready(60.0)
        self.child.proc.send_signal(signal.SIGSTOP)
        self.t0 = time.monotonic()

    def close(self) -> dict:
        stalled = time.monotonic() - self.t0
        self.child.proc.send_signal(signal.SIGCONT)
        self.child.proc.kill()
        self.child.proc.wait(10)
        return {"stalled_s": stalled}


def start(case: str, endpoint: str, team: str, robot: str, env: dict, logdir):
    """The perturbation `case` (one of CASES), running; its close() returns its own figures."""
    if case in ("flood", "member_flood", "info_flood"):
        return Flood(endpoint, team, robot, distinct=case == "member_flood", info=case == "info_flood")
    if case == "stall":
        return StalledSubscriber(endpoint, team, env, logdir)
    raise ValueError(f"unknown perturbation {case!r} (one of {', '.join(CASES)})")


def compare(reference: dict, case: str, f: dict) -> str:
    """One line: the case's rate, period p99 and lost commands against the unperturbed run, PASS/MISS.

    flood: a member flooding its own key costs the others nothing measurable: the allocator keeps its rate
    within 5 % of the unperturbed one (issue 20; each robot's key has a budget, mrta.wire.bounds.Budget, so the
    excess is dropped undecoded); stall: its period p99 within 10 % of the unperturbed run's (issue 8),
    and commands keep arriving (rate >= 90 %)."""
    rate, ref_rate = f["rate_hz_per_robot_mean"], reference["rate_hz_per_robot_mean"]
    p99, ref_p99 = f["period_ms_p99"], reference["period_ms_p99"]
    ok = rate >= (0.95 if case.endswith("flood") else 0.9) * ref_rate and (case != "stall" or p99 <= 1.1 * ref_p99)
    extra = (
        f", {f.get('flood_rate_per_s', 0):.0f} msg/s replayed"
        if case.endswith("flood")
        else f", subscriber stopped {f.get('stalled_s', 0):.1f} s"
    )
    return (
        f"{case}: rate {rate:.1f} Hz (unperturbed {ref_rate:.1f}), period p99 {p99:.1f} ms (unperturbed "
        f"{ref_p99:.1f}), lost commands {f['commands_lost']}/{f['commands'] + f['commands_lost']}{extra}: "
        f"{'PASS' if ok else 'MISS'}"
    )
