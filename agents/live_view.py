"""A robot process in the team's live view: its measured pose, the input it applied, its watchdog events.

Callbacks for the agent's observers (mrta.agents.node.AgentObservers), logged through
mrta.run.live.ProcessLog, off the robot's loop: a slow viewer drops frames, never a control period.
"""

from __future__ import annotations

import time

from mrta.run.live import ProcessLog

POSE_EVERY = 30  # log every 30th state: 1 Hz at the Robotarium's 30 Hz (16 robots' poses cost the viewer more
# messages than the allocator's whole view: docs/performance.md sec. 14)
EVENT_PERIOD = (
    1.0  # s: at most one event line a second, saying how many it stands for (a watchdog under load trips often)
)


def agent_view(robot_id: str, kind: str, every: int = POSE_EVERY):
    """(ProcessLog or None, {observer moment: [callbacks]}) for robot `robot_id` (mrta.agents.node.AgentObservers'
    moments); close the log at exit."""
    from mrta.run import viz_processes as vp

    plog = ProcessLog.from_env()
    if plog is None:
        return None, {}
    count = [0]
    plog.submit(vp.log_agent_style, robot_id, kind)
    last = {"step": -1, "t": 0.0}

    def on_state(msg, _t) -> None:
        last["step"], last["t"] = msg.step, msg.t
        count[0] += 1
        if count[0] % every == 1 or every == 1:
            plog.submit(vp.log_agent_state, robot_id, msg.step, msg.t, kind, msg.x, msg.u)

    folded = {"n": 0, "at": -EVENT_PERIOD}

    def on_event(text: str) -> None:
        folded["n"] += 1
        if (now := time.monotonic()) - folded["at"] >= EVENT_PERIOD:
            more = f" (and {folded['n'] - 1} more events since the last line)" if folded["n"] > 1 else ""
            plog.submit(vp.log_agent_event, robot_id, last["step"], last["t"], text + more)
            folded["n"], folded["at"] = 0, now

    def on_allocator_gone() -> None:  # never folded away
        plog.submit(vp.log_agent_event, robot_id, last["step"], last["t"], "the allocator is gone")

    return plog, {"state": [on_state], "event": [on_event], "allocator_gone": [on_allocator_gone]}
