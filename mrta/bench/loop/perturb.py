"""The loop benchmark's perturbations (issue 8): a flood of replayed states on one key, and a stalled subscriber.

- control_flood: the flooder of member_flood putting on a key no one subscribes (zenoh keeps the puts in the
  flooder's process): what a flood costs the team through the flooder's own CPU alone, on cores it shares;
- flood: this process replays copies of one robot's newest genuine state on its key, paced at up to
  FLOOD_RATE messages per second, on for HALF s and off for HALF s in turn for the whole run (every receiver
  drops them as `old` before decoding: copies spend none of the key's budget);
- member_flood: the same rate of distinct states on that key (new seqs, as a flooding member would send):
  no copies, so each receiver's budget for the key (docs/protocol.md sec. 4.3) is what drops them undecoded;
- info_flood: the same rate on that robot's info key, two models in turn (each a change of its body, which the
  allocator logs: once per few seconds, mrta.wire.bounds.RateLog);
- stall: a child process subscribed to mrta/<team>/** (what a recorder does) is SIGSTOPped for the whole
  run: it stops reading, its link's queue fills; nothing may wait for it (docs/protocol.md sec. 6).
Every flood is on and off in turn: the team's rates in its on halves against its off halves, in the same run
(mrta.bench.loop.phases), are its verdict; the router in front has the team's budgets (`mrta router --budgets`).
"""

from __future__ import annotations

import signal
import sys
import threading
import time

from mrta.bench.loop.phases import flooded_time, on_off_ratio

FLOOD_RATE = 20_000.0  # messages per second (issue 8), while it floods
HALF = 0.5  # s: a flood is on for HALF, off for HALF, in turn (mrta.bench.loop.phases compares the two)
CASES = ("control_flood", "flood", "member_flood", "info_flood", "stall")
FLOODS = ("control_flood", "flood", "member_flood", "info_flood")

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
        self,
        endpoint: str,
        team: str,
        robot: str,
        rate: float = FLOOD_RATE,
        distinct: bool = False,
        info: bool = False,
        unheard: bool = False,
        half: float = HALF,
    ):
        import zenoh

        from mrta.wire import Keys
        from mrta.wire.session import zenoh_config

        self.keys, self.robot, self.rate, self.distinct, self.info = Keys(team), robot, rate, distinct, info
        self.half = half
        self.key = f"mrta-bench/unheard/{robot}" if unheard else (self.keys.info if info else self.keys.state)(robot)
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
        pub = self.session.declare_publisher(self.key)
        while self.newest is None and not self._stop.wait(0.01):
            pass
        payloads = (
            self._models(self.newest) if self.info else self._distinct(self.newest) if self.distinct else [self.newest]
        )
        self.t0 = time.monotonic()
        batch, h = 100, self.half
        while not self._stop.is_set():
            n, into = divmod(time.monotonic() - self.t0, h)
            if int(n) % 2:  # an off half: quiet until the next on half
                self._stop.wait(h - into)
                continue
            for k in range(batch):
                pub.put(payloads[(self.sent + k) % len(payloads)])
            self.sent += batch
            ahead = self.sent / self.rate - (n // 2 * h + into)  # paced on the time flooded so far
            if ahead > 0:
                self._stop.wait(min(ahead, h - into))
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
        t1 = self.t1 or time.monotonic()
        flooded = flooded_time(self.t0, self.half, t1) if self.t0 is not None else 0.0
        return {
            "flood_sent": self.sent,
            "flood_rate_per_s": self.sent / flooded if flooded > 0 else 0.0,
            "flood_robot": self.robot,
            "flood_key": self.key,
            "flood_t0": self.t0,
            "flood_t1": t1,
            "flood_half_s": self.half,
        }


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
    if case in FLOODS:
        distinct = case in ("member_flood", "control_flood")
        return Flood(
            endpoint, team, robot, distinct=distinct, info=case == "info_flood", unheard=case == "control_flood"
        )
    if case == "stall":
        return StalledSubscriber(endpoint, team, env, logdir)
    raise ValueError(f"unknown perturbation {case!r} (one of {', '.join(CASES)})")


def compare(reference: dict, case: str, f: dict, control: dict | None = None) -> str:
    """One line: the case's figures against the unperturbed run's, PASS/MISS.

    A flood (issue 20: a member flooding its own keys costs the others nothing measurable): the team's rate
    with the flood on within 5 % of its rate with it off, in the same run (mrta.bench.loop.phases: the
    allocator's rate and the slowest other robot's); the control flood's ratio (the same flooder heard by no
    one: its own CPU alone) is printed next to it. The flooded robot's own rate is printed, not judged (a
    member flooding its own state key can only confuse what is believed of itself). stall (issue 8): its
    period p99 within 10 % of the unperturbed run's, and commands keep arriving (rate >= 90 %)."""
    p99, ref_p99 = f["period_ms_p99"], reference["period_ms_p99"]
    lost = f"lost commands {f['commands_lost']}/{f['commands'] + f['commands_lost']}"
    if case == "stall":
        rate, ref_rate = f["rate_hz_per_robot_mean"], reference["rate_hz_per_robot_mean"]
        ok = rate >= 0.9 * ref_rate and p99 <= 1.1 * ref_p99
        return (
            f"{case}: rate {rate:.1f} Hz (unperturbed {ref_rate:.1f}), period p99 {p99:.1f} ms (unperturbed "
            f"{ref_p99:.1f}), {lost}, subscriber stopped {f.get('stalled_s', 0):.1f} s: {'PASS' if ok else 'MISS'}"
        )
    flooded = f.get("flood_robot")
    others = sorted(r for r in f["rate_hz_by_robot"] if r != flooded)
    on, off = f["phases"]["on"], f["phases"]["off"]
    ratio = on_off_ratio(f["phases"], others)
    slowest = min((on["rate_hz_by_robot"].get(r, 0.0) for r in others), default=0.0)
    text = (
        f"{case}: flood on / off: allocator {on['allocator_rate_hz']:.1f} / {off['allocator_rate_hz']:.1f} Hz, "
        f"the others ({' '.join(others)}) {slowest:.1f} Hz min on: {ratio:.3f}x"
    )
    if control is not None and control is not f and "phases" in control:
        c = on_off_ratio(control["phases"], others)
        text += f" (the control's {c:.3f}x: {ratio / c:.3f}x of it)" if c > 0 else ""
    whole = f["allocator_rate_hz"] / reference["allocator_rate_hz"]
    return (
        f"{text}; {flooded} (flooded, not judged) {on['rate_hz_by_robot'].get(flooded, 0.0):.1f} Hz on; whole run "
        f"{whole:.3f}x the unperturbed allocator's, period p99 {p99:.1f} ms (unperturbed {ref_p99:.1f}), {lost}, "
        f"{f.get('flood_rate_per_s', 0):.0f} msg/s while on; {_cores(reference, f, control)}: "
        f"{'PASS' if ratio >= 0.95 else 'MISS'}"
    )


def _cores(reference: dict, f: dict, control: dict | None) -> str:
    """The flood's CPU per second flooded: the flooder's (this process), the router's, the allocator's and the
    agents' above the unperturbed run's; the flooder's share of the increases, and its puts' alone (the control
    flood's: zenoh keeps them in its process). Decreases are the noise of two runs, left out of the shares."""
    ref = reference.get("cpu", {})
    duty = 2.0  # the flood is on half the time

    def extra(g: dict, k: str) -> float:
        return duty * (g.get("cpu", {}).get(f"{k}_cores", 0.0) - ref.get(f"{k}_cores", 0.0))

    parts = {k: extra(f, k) for k in ("bench", "router", "allocator", "agents")}
    text = "cores per second flooded over unperturbed: " + ", ".join(
        f"{'flooder' if k == 'bench' else k} {v:+.3f}" for k, v in parts.items()
    )
    total = sum(max(0.0, v) for v in parts.values())
    if total > 0 and f.get("cpu"):
        text += f" (the flooder {100 * max(0.0, parts['bench']) / total:.0f} % of {total:.3f}"
        if control is not None and control is not f:
            text += f"; its puts alone, the control's: {extra(control, 'bench'):.3f}"
        text += ")"
    return text
