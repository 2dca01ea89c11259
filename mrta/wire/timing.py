"""Every period the processes derive from the control period dt: one home, so a change of dt moves them all."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Timing:
    """The multiples of dt (seconds) the agent, the allocator and the learner use; `Timing.of(dt)` makes them."""

    dt: float
    watchdog: float  # agent: zero velocity once the state a command answers is older (real time; --watchdog)
    pose_stale: float  # a ROS 2 body: a pose older than this stops the robot (its stale_after option)
    # agent, real time: filter the held command from this long before its tick on. Not on arrival: on the event
    # schedule the team's commands arrive together just after the grid point, and filtering then delays the rest
    prepare_before: float
    event_deadline: float  # allocator, event schedule: start a step at the latest this long after its grid point
    event_early: float  # allocator, event schedule: a step whose team is in may start this long before its grid point
    psi_fresh: float  # allocator, real time: a Psi younger than this is the learner's answer for this step
    state_max_age: float  # allocator, real time: leave out a member whose newest state is older (--state-max-age)
    psi_period: float  # learner: at most one Psi per robot this often (a quarter period spared for jitter)

    @classmethod
    def of(cls, dt: float) -> Timing:
        return cls(
            dt=dt,
            watchdog=3 * dt,
            pose_stale=3 * dt,
            prepare_before=0.5 * dt,
            event_deadline=0.25 * dt,
            event_early=0.25 * dt,  # the team's states spread over a few ms around the agents' aim
            psi_fresh=max(3 * dt, 0.1),
            state_max_age=max(0.5, 5 * dt),
            psi_period=0.75 * dt,
        )
