"""`mrta allocator`: the central allocator as its own process, a thin shell around allocator/team_step.py.

    mrta allocator --scenario exp1 [--mode robust|baseline] [--realtime [--schedule event|free]] [--steps N] [--out DIR]
                   [--record FILE] [--rerun-url URL] [--connect tcp/HOST:7447 ...]

Team membership is liveliness: the tokens mrta/<team>/alive/agent/<id> (a
subscriber with history, so robots already up are seen at once). A robot of
the scenario that joins is in the next step; one whose token goes away (a
clean exit, or a kill -9: its session dies) is out of the next step. N changes
between steps without a restart (AdaptiveAllocator is keyed by robot id).

Every step it solves from the newest states and Psi (allocator/team_step.py:
the same function the embedded run's loop body is), then publishes one
Command per robot, the Allocation and the Specializations, records the trace
row and logs the step to Rerun. At the end (the scenario's steps, --steps, or
SIGINT/SIGTERM) it writes trace.csv and summary.json into --out, plus the
plots and recording.rrd when the run was not interrupted (mrta.commands.write_run).

Lock-step (default), step k:
  1. wait until every member has published its state for step k (a robot that
     is new, or was left out of a step, is taken at its newest state, whatever
     its step number), re-sending the command of step k-1 to a robot whose
     state k is late (a fresh seq; the robot ignores it if it has moved already);
     after --state-timeout, a member still without that state is taken at its
     newest state from then on (left out while it has none: timeouts counted);
  2. robust mode, a learner alive: wait for the learner's Psi for step k
     (same step, same x) up to --psi-timeout;
  3. team_step; Command(step=k) to every robot, then Allocation, Specializations.
Psi policy (robust mode): the learner's Psi for this state; else the robot's
last Psi while it is at most --psi-max-age old (simulated time in lock-step,
wall time in real time); else the nominal model (no disturbance term). Each
change is logged once per robot and the robot-steps are counted
(summary.json: allocator_events.psi_last_used / psi_nominal).

Real time (--realtime): a step every dt from the newest state of each member
(one older than --state-max-age is left out) and the newest Psi. --schedule
event (default): steps on a grid of period dt, each starting at its grid point
or later, as soon as every member has a fresh state, at the latest
a quarter period after it (mrta.wire.timing) (late members from their last state, counted in
summary.json: allocator_events.late); commands carry `ahead` so agents align
their clocks to the grid (allocator/node/event_gate.py, agents/phase.py).
--schedule free: each step at its grid point from whatever states are in.
"""

from importlib import import_module

# Lazy, as in allocator/__init__.py: `mrta.allocator.node.arguments` (argparse only) must not pull in the solver.
_EXPORTS = {
    "AllocatorNode": "mrta.allocator.node.node",
    "Observers": "mrta.allocator.node.node",
    "StepRecord": "mrta.allocator.node.node",
    "TeamInbox": "mrta.allocator.node.inbox",
    "PsiPolicy": "mrta.allocator.node.psi_policy",
    "LiveView": "mrta.run.live",
    "main": "mrta.allocator.node.process",
    "cmd_allocator": "mrta.allocator.node.process",
}
__all__ = sorted(_EXPORTS)


def __getattr__(name):
    if name in _EXPORTS:
        return getattr(import_module(_EXPORTS[name]), name)
    raise AttributeError(f"module 'mrta.allocator.node' has no attribute {name!r}")
