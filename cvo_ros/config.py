"""Typed configuration, loaded from YAML and saved beside every run's results.

Each section is a small frozen dataclass; unknown keys are errors (a typo must not silently
fall back to a default). ``load_config(path)`` reads an experiment file with the sections
``data``, ``model``, ``train`` and ``strategy``; ``with_overrides`` applies command-line flags.

Every value is checked against its field's type when it is loaded or overridden, and the
error names the key's path (``train.lr: expected a number, got 'fast'``): names (strategy,
action mode, backbone, schedule) are ``Literal`` types, so a misspelt one stops a run before
any data set is made. A string that spells a decimal number (``2e-4``, which YAML 1.1 reads as
a string because it has no dot) is accepted for a float field and converted; integers are
accepted for float fields; nothing else is converted.
"""

from __future__ import annotations

import dataclasses
import math
import re
import types
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import yaml

from .errors import ConfigError


@dataclass(frozen=True)
class DataConfig:
    path: str = "data/sim"            # data set folder (made by `cvo sim` when missing)
    apartments: int = 10              # simulator: apartments to generate
    frames_per_apartment: int = 500
    seed: int = 0                     # simulator seed
    width: int = 341                  # simulator resolution
    height: int = 192
    held_out: int = 0                 # apartments kept out of the sequence entirely
    noise: bool = True
    compressed: bool = False          # simulator: JPEG colour and PNG depth in the bags (7x smaller)
    styles: str = ""                  # simulator: visual styles in blocks ("scandi,classic"); "" drawn per apartment
    motion: Literal["discrete", "continuous", "handheld"] = "discrete"  # simulator: steps, velocity commands per
    #                                                    frame, or a hand-held camera's sub-steps without actions
    limit: int | None = None          # use only the first N apartments of the sequence


@dataclass(frozen=True)
class ModelConfig:
    width: int = 341                  # network input resolution (frames are resized to it)
    height: int = 192
    action: Literal["none", "channel", "embedding"] = "none"
    backbone: Literal["resnet18", "resnet50"] = "resnet18"
    # frames: the paper's input; warped: frame k-1 also re-projected into frame k's view by the
    # commanded step (without the action: by each step there is); the camera comes from the data.
    input: Literal["frames", "warped"] = "frames"
    dropout: float = 0.2              # the head's (the paper's); 0 where a budget leaves the model under-fitted
    # warped, without the action: three scores choose among the steps, plus a correction
    # (learned with a cross-entropy against the nearest step; see cvo_ros.model.network)
    mixture: bool = False
    # with mixture: a second stage corrects the step chosen, as a model with the action would
    refine: bool = False
    # A checkpoint every model of an experiment starts from (the sequence, scratch, joint)
    # instead of random weights; an action="channel" one may start an action="none" model.
    init: str | None = None


def require(ok: bool, name: str, expected: str, value) -> None:
    """A ``ConfigError`` naming the field ``name`` unless ``ok``."""
    if not ok:
        raise ConfigError(f"{name}: expected {expected}, got {value!r}")


@dataclass(frozen=True)
class TrainConfig:
    lr: float = 2e-4
    batch_size: int = 32
    epochs: int = 40
    patience: int = 6
    seed: int = 0
    threads: int | None = None        # torch threads; None keeps torch's default
    augment: bool = False             # mirror / swap augmentations
    eval_batch_size: int = 64
    device: str = "cpu"
    lr_schedule: Literal["constant", "cosine"] = "constant"  # cosine: lr decays to 0 over `epochs`, within each fit
    keep_initial: bool = False        # the starting weights compete as epoch 0: an update that does not
                                      # beat them on validation leaves the model as it was
    max_steps: int | None = None      # stop each fit after this many optimiser steps (smoke runs, benchmarks)
    # What the targets are: ground_truth poses; geometric labels (the pairs' verified alignments,
    # as hybrid makes them with the network in force; unverified pairs carry none); auto: ground truth where
    # the pair has it, geometric otherwise.
    supervision: Literal["ground_truth", "geometric", "auto"] = "ground_truth"

    def __post_init__(self):
        # Refused where a configuration is read, not met in every fit: a live learner failed each
        # apartment (no batches) or used it up with no epoch at all, and then refused its own state.
        for name in ("batch_size", "eval_batch_size", "epochs", "patience"):
            require(getattr(self, name) >= 1, f"train.{name}", "at least 1", getattr(self, name))
        require(self.threads is None or self.threads >= 0, "train.threads", "0 (torch's default) or more",
                self.threads)
        require(self.max_steps is None or self.max_steps >= 1, "train.max_steps", "at least 1 (none: no limit)",
                self.max_steps)
        require(math.isfinite(self.lr) and self.lr >= 0, "train.lr", "a learning rate >= 0", self.lr)
        require(re.fullmatch(r"cpu|cuda(:\d+)?|mps", str(self.device)) is not None, "train.device",
                "cpu, cuda, cuda:N or mps", self.device)


@dataclass(frozen=True)
class StrategyConfig:
    # "joint" is not a strategy but the offline protocol's upper bound (cvo continual runs it).
    name: Literal["naive", "ewc", "lwf", "replay", "derpp", "joint"] = "naive"
    ewc_lambda: float = 0.25
    lwf_alpha: float = 0.5
    memory: float = 0.0               # replay memory: a count (>= 1) or a fraction of an apartment (< 1)
    derpp_alpha: float = 0.5
    derpp_beta: float = 0.5
    options: dict = field(default_factory=dict)

    def __post_init__(self):
        for name in ("ewc_lambda", "lwf_alpha", "memory", "derpp_alpha", "derpp_beta"):
            value = getattr(self, name)
            require(math.isfinite(value) and value >= 0, f"strategy.{name}", "a number >= 0", value)


@dataclass(frozen=True)
class ExperimentConfig:
    name: str = "experiment"
    data: DataConfig = field(default_factory=DataConfig)
    model: ModelConfig = field(default_factory=ModelConfig)
    train: TrainConfig = field(default_factory=TrainConfig)
    strategy: StrategyConfig = field(default_factory=StrategyConfig)
    scratch: bool = True              # train a model from scratch per apartment (for FWT)


ACTION_MODES = typing.get_args(typing.get_type_hints(ModelConfig)["action"])
BACKBONES = typing.get_args(typing.get_type_hints(ModelConfig)["backbone"])
LR_SCHEDULES = typing.get_args(typing.get_type_hints(TrainConfig)["lr_schedule"])
STRATEGY_NAMES = typing.get_args(typing.get_type_hints(StrategyConfig)["name"])
# How a pair becomes a displacement: the network alone, network -> alignment -> verification,
# or the alignment from the action's expected motion (cvo_ros.model.inference).
ESTIMATE_MODES = ("learned", "hybrid", "geometric")

_DECIMAL = re.compile(r"[+-]?(\d+\.?\d*|\.\d+)([eE][+-]?\d+)?")


def _type_name(hint) -> str:
    return {bool: "true or false", int: "an integer", float: "a number", str: "a string",
            dict: "a mapping"}.get(hint, getattr(hint, "__name__", str(hint)))


def check_value(hint, value, where: str):
    """``value`` as field type ``hint`` wants it, or a ``ConfigError`` naming ``where``."""
    origin = typing.get_origin(hint)
    if origin is Literal:
        choices = typing.get_args(hint)
        if value not in choices:
            raise ConfigError(f"{where}: expected one of {', '.join(map(str, choices))}, got {value!r}")
        return value
    if origin in (typing.Union, types.UnionType):
        options = typing.get_args(hint)
        if value is None and type(None) in options:
            return None
        for option in options:
            if option is not type(None):
                try:
                    return check_value(option, value, where)
                except ConfigError:
                    pass
        wanted = " or ".join(_type_name(o) if o is not type(None) else "null" for o in options)
        raise ConfigError(f"{where}: expected {wanted}, got {value!r}")
    if dataclasses.is_dataclass(hint):
        return from_dict(hint, value, where)
    ok = {
        bool: isinstance(value, bool),
        int: isinstance(value, int) and not isinstance(value, bool),
        float: isinstance(value, (int, float)) and not isinstance(value, bool),
        str: isinstance(value, str),
        dict: isinstance(value, dict),
    }.get(origin or hint)
    if ok is None:
        raise TypeError(f"{where}: no check for field type {hint!r}")  # a new field type: add its check here
    if hint is float and isinstance(value, str) and _DECIMAL.fullmatch(value.strip()):
        return float(value)
    if not ok:
        shown = repr(value) if isinstance(value, (str, bool, int, float)) or value is None else type(value).__name__
        raise ConfigError(f"{where}: expected {_type_name(origin or hint)}, got {shown}")
    return float(value) if hint is float else value


def from_dict(cls, raw, where: str = ""):
    """Build dataclass ``cls`` from a mapping, checking every value against its field's type.

    ``where`` is the key path of ``raw`` (``"train"``); errors name the full path of the key.
    """
    if raw is None:
        return cls()
    if not isinstance(raw, dict):
        raise ConfigError(f"{where or cls.__name__}: expected a mapping, got {type(raw).__name__}")
    hints = typing.get_type_hints(cls)
    names = [f.name for f in dataclasses.fields(cls)]
    unknown = sorted(map(str, set(raw) - set(names)))
    if unknown:
        raise ConfigError(f"{where or cls.__name__}: unknown keys {unknown} (known: {sorted(names)})")
    return cls(**{key: check_value(hints[key], value, f"{where}.{key}" if where else str(key))
                  for key, value in raw.items()})


def to_dict(config) -> dict:
    return dataclasses.asdict(config)


def load_config(path, cls=ExperimentConfig):
    path = Path(path)
    try:
        raw = yaml.safe_load(path.read_text()) or {}
    except FileNotFoundError as err:
        raise ConfigError(f"no configuration file {path}") from err
    except (OSError, UnicodeDecodeError) as err:  # a folder, an unreadable or binary file
        raise ConfigError(f"{path}: cannot read the configuration: {err}") from err
    except yaml.YAMLError as err:
        raise ConfigError(f"{path}: invalid YAML: {err}") from err
    try:
        return from_dict(cls, raw)
    except ConfigError as err:
        raise ConfigError(f"{path}: {err}") from err


def save_config(config, path) -> None:
    Path(path).write_text(yaml.safe_dump(to_dict(config), sort_keys=False))


def parse_settings(items) -> dict[str, dict]:
    """``["train.lr=2e-5", "strategy.options={replay_batch: 8}"]`` -> ``{"train": {"lr": "2e-5"}, ...}``:
    the command line's ``--set SECTION.KEY=VALUE``, each value read as YAML (then checked by
    ``with_overrides`` as a file's would be); a later setting of one key wins."""
    sections: dict[str, dict] = {}
    known = [name for name, hint in typing.get_type_hints(ExperimentConfig).items() if dataclasses.is_dataclass(hint)]
    for item in items or ():
        key, sep, text = str(item).partition("=")
        section, dot, name = key.strip().partition(".")
        if not sep or not dot or not name or "." in name:
            raise ConfigError(f"--set {item!r}: expected SECTION.KEY=VALUE, e.g. train.lr=2e-5")
        if section not in known:
            raise ConfigError(f"--set {item!r}: no section {section!r} (known: {', '.join(known)})")
        try:
            value = yaml.safe_load(text) if text.strip() else None
        except yaml.YAMLError as err:
            raise ConfigError(f"--set {item!r}: invalid YAML value ({getattr(err, 'problem', None) or err})") from err
        sections.setdefault(section, {})[name] = value
    return sections


def with_overrides(config, **sections):
    """``with_overrides(cfg, strategy={"name": "ewc"}, model={"action": "channel"})``, checked as a file is."""
    changes = {}
    for name, values in sections.items():
        if values:
            section = getattr(config, name)
            changes[name] = from_dict(type(section), {**to_dict(section), **values}, name)
    return dataclasses.replace(config, **changes)
