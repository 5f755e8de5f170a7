"""Continual learning: the trainer, strategies, replay memory, metrics and the experiment.

Public API (imported lazily so that ``import cvo_ros.continual`` and the ``cvo`` command stay
light): ``ContinualLearner``, ``Experience``, ``LearnResult`` (engine), ``STRATEGIES``,
``make_strategy`` (strategies), ``ReplayMemory`` (memory), ``run_experiment``,
``load_results`` (experiment), ``Trainer``, ``pose_loss`` (trainer), ``train_joint`` (joint).
"""

from __future__ import annotations

from .._lazy import lazy_exports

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
    "train_joint": "joint",
}

__getattr__, __dir__, __all__ = lazy_exports(__name__, _EXPORTS)
