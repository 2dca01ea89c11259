"""The learner process, `mrta learner`: robot states in, each robot's Psi hull vertices out.

    mrta learner --scenario exp1 --connect tcp/127.0.0.1:7447            # a-priori GPs
    mrta learner --scenario exp1 --online -e tcp/...                     # learned while the team works
    mrta learner --scenario exp1 --online --realtime -e tcp/...          # ... by a real-time team

Subscribes to every robot's state (`mrta/<team>/robot/*/state`) and answers valid, plausible
RobotStates of scenario robots with a Psi on `mrta/<team>/psi/<robot>`: the vertices of
the robot's disturbance box at that state, with the state's step and seq, computed on the
zenoh callback thread from the current model, so the answer never waits for training.
At most one Psi per robot per period (0.75 dt apart); in lock-step (default) also at once
for each new step. Real time (`--realtime`, which the launcher passes for a real-time team)
publishes with congestion control drop.
Malformed, spoofed, unknown-robot or wrong-kind states, and states the robot cannot have
reached (mrta.wire.bounds: outside the arena, old or far-ahead seq, a jump) are counted
(DropCounter) and dropped; the process keeps serving.

A-priori mode (default): the models are `mrta.run.embedded.disturbance_models(scenario, seed)`,
the embedded run's own, and the payload's x is the float64 state the agent sent, so Psi is
bit-identical to the embedded run's at the same state (the lock-step equivalence of the
distributed system relies on it). model_version stays 0.

Online mode: starts from no data (zero disturbance); mrta.learner.online.OnlineLearner holds the
samples and models, mrta.learner.refit runs the fits on background threads.
- Lock-step (default): the states follow the deterministic step schedule of the embedded run
  (mrta.learner.refit.SteppedLearner, the scenario's [learner] refit_delay, or --refit-delay): the
  state of step k >= 1 carries the sample of the interval k-1 -> k; a refit started at step k
  (from the samples up to step k) answers the states of steps >= k + d, and the answer to a
  state of step k waits for the refits due by then (the allocator waits for a lock-step Psi up
  to its --psi-timeout). So `mrta launch --online` equals `mrta run --online`, step for step.
  These states are answered on the zenoh callback thread.
- Real time (`--realtime`, which the launcher passes for a real-time team): the callback
  answers from the current model slot (an atomic read), then hands the state to the trainer
  thread through a bounded queue (full: counted, dropped). The trainer adds the samples and submits a robot's refit when `--refit-samples` new samples
  are stored or, if it has any new sample, every `--refit-every` seconds; the fits run on an
  AsyncRefitter's thread and are swapped in as they finish, model_version + 1. Fits are
  bounded by the buffer capacity (far cheaper with the hyperparameters kept than re-optimised,
  which OnlineLearner does only every few refits: docs/performance.md sec. 5). numpy/LAPACK
  release the GIL during the heavy parts; the switch interval is lowered to 1 ms so the
  callback waits at most that long for the GIL while a fit runs in Python code;
- main thread: heartbeat every second until SIGINT/SIGTERM or the launcher's death
  (mrta.wire.process.stop_event), then stops the trainer, closes the session (try/finally)
  and logs one `stats {json}` line on stderr: Psi published, drops by reas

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
