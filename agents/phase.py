"""Phase alignment of a real-time agent's clock to the allocator's step grid (the event schedule). Pure, no clock.

An allocator on the event schedule (allocator/node/event_gate.py) puts in each command `ahead`: how long
before its step's grid point the state the command answers reached it (negative: after it). An agent
whose states come too early waits in the allocator's inbox (the sampling wait, part of its latency); one
whose states come after the grid point holds the step back, up to the deadline. So the agent moves its
next tick by part of (ahead - lead): its states then arrive `lead` seconds before the grid point.

Every input is bounded: only the commands the agent applies are heard (fresh, from the instance it
follows: agents/node/inbox.py's CommandInbox); an `ahead` outside what the event gate can produce
([-dt, the freshness window + the event schedule's early window]: a step may start that long before its
grid point, and a state used later than the freshness window after it would have made the command stale) is
ignored and counted; the error is taken modulo dt; and a tick moves by at most `max_shift` dt per
period, so whatever the commands say, each period of the robot stays within [1 - max_shift, 1 +
max_shift] dt. After a move, commands answering states sent before it are not heard (they describe
the old phase: hearing them would correct twice).
"""

from __future__ import annotations

from mrta.wire.timing import Timing

# s: aim each state this long before the grid point. A step starts at its grid point or at the team's last state,
# whichever comes later, so a lead beyond the spread of the team's arrivals is only waited out (1 ms beat 2 ms:
# docs/performance.md sec. 2)
PHASE_LEAD = 0.001
PHASE_GAIN = 0.5  # the share of the phase error corrected in one move (smoothing out one period's jitter)
PHASE_MAX_SHIFT = 0.1  # a tick moves by at most this fraction of dt per period


class PhaseAligner:
    def __init__(
        self,
        dt: float,
        window: float,
        lead: float = PHASE_LEAD,
        gain: float = PHASE_GAIN,
        max_shift: float = PHASE_MAX_SHIFT,
    ):
        if not (dt > 0 and window > 0 and 0 <= lead < dt and 0 < gain <= 1 and 0 <= max_shift < 1):
            raise ValueError("phase alignment: dt, window > 0; 0 <= lead < dt; 0 < gain <= 1; 0 <= max_shift < 1")
        self.dt, self.window, self.lead, self.gain, self.max_shift = dt, window, lead, gain, max_shift
        self.most_ahead = window + Timing.of(dt).event_early  # the largest `ahead` the event gate can give
        self._error: float | None = None  # the newest phase error heard, not yet acted on
        self._from_seq = -1  # hear only commands answering states from this seq on
        self._heard_cmd: tuple[str, int] | None = None  # (instance, seq) of the last command heard
        self.heard = self.ignored = self.moves = 0
        self.moved = 0.0  # s, the sum of the moves (the offset from the agent's own period grid)

    def hear(self, instance: str, seq: int, answers: int, ahead: float | None) -> None:
        """An applied command's hint (call it with each command the agent applies, repeats are ignored)."""
        if ahead is None or (instance, seq) == self._heard_cmd:
            return
        self._heard_cmd = (instance, seq)
        if not -self.dt <= ahead <= self.most_ahead:  # NaN too
            self.ignored += 1  # no event gate says this: forged, or another allocator's bug
            return
        if answers < self._from_seq:
            return  # a state of the phase before the last move
        self.heard += 1
        self._error = (ahead - self.lead + self.dt / 2) % self.dt - self.dt / 2  # in [-dt/2, dt/2)

    def next_tick(self, tick: float, next_seq: int) -> float:
        """The tick after `tick`: one period on, moved toward the grid by at most max_shift dt.

        next_seq: the seq of the state the agent publishes next (the first of the new phase)."""
        shift = 0.0
        if self._error is not None:
            bound = self.max_shift * self.dt
            shift = min(max(self.gain * self._error, -bound), bound)
            self._error = None
            if shift != 0.0:
                self._from_seq = next_seq
                self.moves += 1
                self.moved += shift
        return tick + self.dt + shift

    def stats(self) -> dict:
        return {
            "phase_heard": self.heard,
            "phase_ignored": self.ignored,
            "phase_moves": self.moves,
            "phase_moved_s": self.moved,
        }
