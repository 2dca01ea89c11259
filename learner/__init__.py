"""Learning the robots' disturbances with Gaussian processes (an algorithm core).

    from mrta.learner import OnlineLearner, DisturbanceGP, GPConfig

`DisturbanceGP` is one robot's model (fit on states and labels, `psi(x)` the
hull vertices the robust rows use); `OnlineLearner` keeps a bounded sample
buffer and a model per robot (or per kind) and refits as samples arrive;
`AsyncRefitter` runs its refits on a background thread (no transport needed),
`SteppedLearner` schedules them by control step (deterministic). Names are
imported lazily (scikit-learn takes a second to import).
"""

from importlib import import_module
from typing import Any

_EXPORTS = {
    "OnlineLearner": "mrta.learner.online",
    "PsiEstimate": "mrta.learner.online",
    "DisturbanceGP": "mrta.learner.gp",
    "GPConfig": "mrta.learner.gp",
    "load_model": "mrta.learner.gp",
    "save_model": "mrta.learner.gp",
    "residual_label": "mrta.learner.dataset",
    "AsyncRefitter": "mrta.learner.refit",
    "SteppedLearner": "mrta.learner.refit",
}
__all__ = sorted(_EXPORTS)


def __getattr__(name: str) -> Any:
    if name in _EXPORTS:
        return getattr(import_module(_EXPORTS[name]), name)
    raise AttributeError(f"module 'learner' has no attribute {name!r}")
