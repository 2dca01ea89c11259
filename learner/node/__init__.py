"""The learner process, `mrta learner`: robot states in, each robot's Psi hull vertices out.

    mrta learner --scenario exp1 --connect tcp/127.0.0.1:7447            # a-priori GPs
    mrta learner --scenario exp1 --online [--realtime] -e tcp/...        # learned while the team works

It answers each valid, plausible state of a scenario robot with a Psi on mrta/<team>/psi/<robot> (the
box's vertices at that state, with its step and seq; docs/protocol.md sec. 3.6), computed on the zenoh
callback thread from the current model, so an answer never waits for training; at most one per robot
per 0.75 dt, and in lock-step also one per new step. Everything else is counted and dropped. A priori,
the models are the embedded run's own, so Psi is bit-identical to it at the same state. Online, it starts
from no data: in lock-step on the embedded run's deterministic step schedule (so `mrta launch --online`
equals `mrta run --online`, step for step); in real time a trainer thread refits in the background and
swaps each model in as it finishes (model_version + 1).

Split by job as allocator/node/ is: node.py (the states in, Psi out, on the callback), trainer.py
(real-time online learning on its own thread), view.py (the live view), process.py (the zenoh
session around them), arguments.py (the command line).
"""

from importlib import import_module

_EXPORTS = {
    "LearnerNode": "mrta.learner.node.node",
    "Trainer": "mrta.learner.node.trainer",
    "main": "mrta.learner.node.process",
    "add_command": "mrta.learner.node.arguments",
}
__all__ = sorted(_EXPORTS)


def __getattr__(name):
    if name in _EXPORTS:
        return getattr(import_module(_EXPORTS[name]), name)
    raise AttributeError(f"module 'mrta.learner.node' has no attribute {name!r}")
