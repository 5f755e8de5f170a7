"""The VO network, its data pipeline, checkpoints and inference.

Public API (imported lazily, so that ``import cvo_ros.model`` and the ``cvo`` command stay
light): ``build_model``, ``PairStore``, ``Batch``, ``load_apartment``, ``save_checkpoint``,
``load_checkpoint``, ``Estimator``, ``pretrained_path``.
"""

from __future__ import annotations

from .._lazy import lazy_exports

_EXPORTS = {
    "build_model": "network",
    "VONet": "network",
    "count_parameters": "network",
    "PairStore": "data",
    "Batch": "data",
    "load_apartment": "data",
    "prepare_frame": "preprocess",
    "pack": "preprocess",
    "save_checkpoint": "checkpoint",
    "load_checkpoint": "checkpoint",
    "read_meta": "checkpoint",
    "Estimator": "inference",
    "pretrained_path": "checkpoint",
}

__getattr__, __dir__, __all__ = lazy_exports(__name__, _EXPORTS)
