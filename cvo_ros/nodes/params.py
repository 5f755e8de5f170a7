"""Typed node parameters: one frozen dataclass per node, declared on the node from its defaults.

Every field becomes a ROS parameter of the same name (nested dataclasses become dotted names,
``topics.rgb``), so ``config/vo.yaml`` / ``config/learner.yaml`` and ``-p k:=v`` set them; a
node started without arguments runs on these defaults. ROS parameters cannot be None, so
"use the default" is spelled ``""`` for paths and ``0`` for counts.
"""

from __future__ import annotations

import dataclasses
import typing
from dataclasses import dataclass, field

from ..bagio import Topics


@dataclass(frozen=True)
class VoParams:
    checkpoint: str = ""              # "" = the shipped pretrained checkpoint
    compressed: bool = False          # subscribe to rgb/image/compressed + depth/image/compressedDepth
    pair_all: bool = False            # pair every consecutive frame (action-free streams)
    threads: int = 1                  # torch threads for inference
    covariance_scale: float = 1.0     # multiplies the checkpoint's validation variances
    max_queue: int = 100              # pairs waiting for inference before the oldest is dropped
    max_invalid_depth: float = 0.5    # a depth image with more invalid (NaN) pixels is rejected
    diagnostics_period: float = 1.0   # seconds between /diagnostics messages
    odom_frame: str = "odom"
    base_frame: str = "base_link"
    topics: Topics = field(default_factory=Topics)


@dataclass(frozen=True)
class LearnerParams:
    checkpoint: str = ""              # starting model; "" = the shipped pretrained checkpoint
    state_dir: str = "learner_state"  # samples, learner state and exported checkpoints
    strategy: str = "naive"           # naive | ewc | lwf | replay | derpp
    epochs: int = 5
    patience: int = 2
    keep_initial: bool = True         # publish an update only if it beats the current model on validation
    batch_size: int = 16
    lr: float = 2e-4
    memory: float = 0.0               # replay memory: a count (>= 1) or a fraction of an apartment
    threads: int = 1                  # torch threads of the training worker
    width: int = 0                    # model resolution; 0 = the checkpoint's
    height: int = 0
    val_fraction: float = 0.06        # share of an apartment's pairs (whole episodes) for validation
    test_fraction: float = 0.12       # ... held out to measure forgetting, never trained on
    seed: int = 0
    compressed: bool = False
    pair_all: bool = False
    max_invalid_depth: float = 0.5
    diagnostics_period: float = 1.0
    topics: Topics = field(default_factory=Topics)


def _flatten(cls, prefix=""):
    hints = typing.get_type_hints(cls)
    for f in dataclasses.fields(cls):
        hint = hints[f.name]
        default = f.default if f.default is not dataclasses.MISSING else f.default_factory()
        if dataclasses.is_dataclass(hint):
            yield from ((f"{prefix}{f.name}.{k}", v) for k, v in _flatten(hint))
        else:
            yield f"{prefix}{f.name}", default


def defaults(cls) -> dict:
    """The flat ``{dotted name: default}`` of a parameter dataclass (what the YAML files mirror)."""
    return dict(_flatten(cls))


def build(cls, values: dict):
    """The dataclass ``cls`` from flat dotted ``values`` (missing names keep their defaults)."""
    hints = typing.get_type_hints(cls)
    kwargs = {}
    for f in dataclasses.fields(cls):
        hint = hints[f.name]
        if dataclasses.is_dataclass(hint):
            sub = {k[len(f.name) + 1:]: v for k, v in values.items() if k.startswith(f.name + ".")}
            kwargs[f.name] = build(hint, sub)
        elif f.name in values:
            kwargs[f.name] = values[f.name]
    return cls(**kwargs)


def declare(node, cls):
    """Declare every field of ``cls`` on ``node`` (default = the dataclass default) and read them back."""
    values = {}
    for name, default in defaults(cls).items():
        values[name] = node.declare_parameter(name, default).value
    return build(cls, values)
