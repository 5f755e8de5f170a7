"""Continual learning: the trainer, strategies, replay memory, metrics and the experiment.

Public API (imported lazily so that ``import cvo_ros.continual`` and the ``cvo`` command stay
light): ``ContinualLearner``, ``Experience``, ``LearnResult`` (engine), ``STRATEGIES``,
``make_strategy`` (strategies), ``ReplayMemory`` (memory), ``run_experiment``,
``load_results`` (experiment), ``Trainer``, ``pose_loss``, ``evaluate`` (trainer).
"""

from __future__ import annotations

import importlib

_EXPORTS = {
    "ContinualLearner": "engine",
    "Experience": "engine",
    "LearnResult": "engine",
    "STRATEGIES": "strategies",
    "make_strategy": "strategies",
    "Strategy": "strategies",
    "ReplayMemory": "memory",
    "run_experiment": "experiment",
    "load_results": "experiment",
    "Trainer": "trainer",
    "pose_loss": "trainer",
    "evaluate": "trainer",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str):
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(f"{__name__}.{module}"), name)
    globals()[name] = value
    return value


def __dir__():
    return __all__
