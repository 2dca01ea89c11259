"""The learner process, `mrta learner`: robot states in, each robot's Psi hull vertices out.

    mrta learner --scenario exp1 --connect tcp/127.0.0.1:7447            # a-priori GPs
    mrta learner --scenario exp1 --online [--realtime] -e tcp/...        # learned while the team works

It answers each valid, plausible state of a scenario robot with a Psi on mrta/<team>/psi/<robot>
(docs/protocol.md sec. 3.6), computed on the zenoh callback thread from the current model so an answer never
waits for training; at most one per robot per 0.75 dt (and per step in lock-step); anything else is counted
and dropped. A priori the models are the embedded run's own (Psi bit-identical at the same state); online,
lock-step follows the embedded run's step schedule (`mrta launch --online` equals `mrta run --online`) and
real time refits on a trainer thread, swapping each model in as it finishes. Split by job as allocator/node/
is: node.py (states in, Psi out), trainer.py (online refits), view.py (the live view), process.py (the zenoh
session), arguments.py (the command line).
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
