"""The VO network, its data pipeline, checkpoints and inference.

Public API (imported lazily, so that ``import cvo_ros.model`` and the ``cvo`` command stay
light): ``build_model``, ``PairStore``, ``Batch``, ``load_apartment``, ``save_checkpoint``,
``load_checkpoint``, ``Estimator``, ``pretrained_path``.
"""

from __future__ import annotations

import importlib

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
