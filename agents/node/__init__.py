"""`mrta agent`: one robot as its own process: a Body (agents/body.py) in a loop, its state out, commands in.

    mrta agent --id r1 --scenario exp1 [--realtime] [--watchdog S] [--connect tcp/HOST:7447 ...]

Publishes RobotState on mrta/<team>/robot/<id>/state, subscribes to Command on
mrta/<team>/robot/<id>/cmd, holds the liveliness token
mrta/<team>/alive/agent/<id>/<instance> and publishes heartbeats. Prints "agent <id> ready"
once subscribed and publishing.

Freshness and binding (protocol v2, docs/protocol.md sec. 3.3): every state it
publishes carries its own counter `seq` (from a random start), and it applies a
command only if the command *answers* one of its own states sent within the
freshness window, on its own clock, and comes from the allocator instance it
follows. So a queued, delayed or replayed command is never applied, whatever the
network did; such commands are counted as `stale`, commands of another instance
as `unbound`. It follows one instance at a time (one with a liveliness token
alive/allocator/<name>/<instance>): the first whose command it applies; it lets
go of it when that token goes away (it then stops at once) or when the instance
has sent nothing applicable for a watchdog period (the watchdog has stopped the
robot anyway), and then follows the next instance whose command it can apply.
A DELETE of any other token changes nothing; the command seq is never used for
ordering (a forged seq far ahead locks nobody out).

Lock-step (default): the robot moves only when told. It publishes its state
for step k (step 0, its initial state, at start) and re-publishes it (a new
seq each time) every `republish` seconds until a command answering one of its
states of this step arrives; it then applies that command for exactly one dt and
publishes the result as step command.step + 1. A command answering a state from
before its last move is stale, so a re-sent or duplicated command never moves the
robot twice. Freshness window: max(watchdog, LOCKSTEP_WINDOW).

Real time (--realtime): a fixed-rate loop at 1/dt on the robot's own clock:
apply the held command while the state it answers is at most `watchdog`
seconds old (default 3 dt), otherwise zero velocity (the watchdog), integrate,
publish. Commands of an allocator on the event schedule say how long before
its step the state they answer arrived (`ahead`); the loop moves its next tick
by a bounded part of that (agents/phase.py), so its states arrive just before
the allocator's steps. Between ticks, from half a period before the tick on
(mrta.wire.timing: prepare_before), the loop passes the held command through the robot's safety
filter (below) and each command accepted after that as it arrives, against the
body's state then, which for the simulated body is the state it will move from;
the tick applies that answer while the command and the state are the same (else
it filters again), so the tick itself only integrates and publishes: a team
phase-aligned to one grid puts its states out together, and a filter in every
tick was a burst that delayed them all.

Both modes: malformed commands, commands on a wrong key or for another robot
are counted and dropped (mrta.wire.DropCounter) and never move the robot.
Robot-side safety (agents/guard.py): every command's input passes the robot's own
barrier filter (the arena boundary and the robots it hears on robot/*/state, the
allocator's radius and gain) before the body gets it, so a command that would
collide or leave the arena is corrected at the robot, whoever sent it; what the
allocator's own filter sent comes through unchanged, bit for bit.

SIGINT/SIGTERM: exit 0 within a control period or so, session closed in every
case; the last stdout line is `stats {json}` (commands applied, stale, unbound,
watchdog trips, corrected by the safety filter, drops by reason).
Split by job as allocator/node/ is: inbox.py (the commands it may apply: freshness and binding),
loop.py (the robot's loop, lock-step and real time), process.py (the zenoh session around them);
its arguments are agents/arguments.py.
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
