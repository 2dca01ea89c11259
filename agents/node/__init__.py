"""`mrta agent`: one robot as its own process: a Body (agents/body.py) in a loop, its state out, commands in.

    mrta agent --id r1 --scenario exp1 [--realtime] [--watchdog S] [--connect tcp/HOST:7447 ...]

Publishes RobotState on mrta/<team>/robot/<id>/state, takes Command from mrta/<team>/robot/<id>/cmd,
holds the liveliness token mrta/<team>/alive/agent/<id>/<instance>; prints "agent <id> ready" once
subscribed and publishing. It applies only commands that answer one of its own recent states and come
from the allocator instance it follows, so a queued, delayed or replayed command never moves it; in
lock-step it moves only when told, one dt per command; in real time it applies the held command at each
tick while the state it answers is fresh (else zero velocity: the watchdog), and every input first passes
the robot's own safety filter (agents/guard.py). The rules, for any implementation: docs/protocol.md
sec. 3.3 and 4.2. SIGINT/SIGTERM: exit 0 within a period or so; the last stdout line is `stats {json}`.

Split by job as allocator/node/ is: inbox.py (which commands it may apply), loop.py (lock-step and real
time), process.py (the zenoh session); its arguments are agents/arguments.py.
"""

from importlib import import_module

_EXPORTS = {
    "AgentObservers": "mrta.agents.node.inbox",
    "CommandInbox": "mrta.agents.node.inbox",
    "Agent": "mrta.agents.node.loop",
    "main": "mrta.agents.node.process",
    "cmd_agent": "mrta.agents.node.process",
}
__all__ = sorted(_EXPORTS)


def __getattr__(name):
    if name in _EXPORTS:
        return getattr(import_module(_EXPORTS[name]), name)
    raise AttributeError(f"module 'mrta.agents.node' has no attribute {name!r}")
