"""`mrta allocator`: the central allocator as its own process, a thin shell around allocator/team_step.py.

    mrta allocator --scenario exp1 [--mode robust|baseline] [--realtime [--schedule event|free]] [--steps N]
                   [--out DIR] [--record FILE] [--rerun-url URL] [--connect tcp/HOST:7447 ...]

Membership is liveliness (the tokens mrta/<team>/alive/agent/*/*, with history): a robot that joins is in
the next step, one whose token goes away is out of it, without a restart. Every step it solves from the
newest states and Psi (team_step, the embedded run's own loop body), then publishes one Command per robot,
the Allocation and the Specializations; at the end it writes the run's outputs (mrta.run.outputs.write_outputs).
Lock-step waits for every member's state of step k (and, robust with a learner, its Psi), up to
--state-timeout and --psi-timeout; real time steps every dt on the event schedule (as soon as the team's
fresh states are in, a quarter period after the grid point at the latest; commands carry `ahead`) or the
free one. Psi policy: the learner's Psi for this state, else the robot's last one up to --psi-max-age, else
the nominal model. The cycle, for any implementation: docs/protocol.md sec. 3 (lock-step cycle).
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
