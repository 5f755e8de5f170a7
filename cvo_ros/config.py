"""Typed configuration, loaded from YAML and saved beside every run's results.

Each section is a small frozen dataclass; unknown keys are errors (a typo must not silently
fall back to a default). ``load_config(path)`` reads an experiment file with the sections
``data``, ``model``, ``train`` and ``strategy``; ``with_overrides`` applies command-line flags.
"""

from __future__ import annotations

import dataclasses
import typing
from dataclasses import dataclass, field
from pathlib import Path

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
    limit: int | None = None          # use only the first N apartments of the sequence


@dataclass(frozen=True)
class ModelConfig:
    width: int = 341                  # network input resolution (frames are resized to it)
    height: int = 192
    action: str = "none"              # none | channel | embedding
    backbone: str = "resnet18"        # resnet18 | resnet50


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
    lr_schedule: str = "constant"     # constant | cosine (lr decays to 0 over `epochs`, within each fit)
    keep_initial: bool = False        # the starting weights compete as epoch 0: an update that does not
                                      # beat them on validation leaves the model as it was


@dataclass(frozen=True)
class StrategyConfig:
    name: str = "naive"
    ewc_lambda: float = 0.25
    lwf_alpha: float = 0.5
    memory: float = 0                 # replay memory: a count (>= 1) or a fraction of an apartment (< 1)
    derpp_alpha: float = 0.5
    derpp_beta: float = 0.5
    options: dict = field(default_factory=dict)


@dataclass(frozen=True)
class ExperimentConfig:
    name: str = "experiment"
    data: DataConfig = field(default_factory=DataConfig)
    model: ModelConfig = field(default_factory=ModelConfig)
    train: TrainConfig = field(default_factory=TrainConfig)
    strategy: StrategyConfig = field(default_factory=StrategyConfig)
    scratch: bool = True              # train a model from scratch per apartment (for FWT)


def from_dict(cls, raw, where: str = ""):
    """Build dataclass ``cls`` from a mapping, recursing into nested dataclass fields."""
    if raw is None:
        return cls()
    if not isinstance(raw, dict):
        raise ConfigError(f"{where or cls.__name__}: expected a mapping, got {type(raw).__name__}")
    hints = typing.get_type_hints(cls)
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(raw) - names)
    if unknown:
        raise ConfigError(f"{where or cls.__name__}: unknown keys {unknown} (known: {sorted(names)})")
    kwargs = {}
    for key, value in raw.items():
        hint = hints[key]
        if dataclasses.is_dataclass(hint):
            kwargs[key] = from_dict(hint, value, f"{where}.{key}".lstrip("."))
        else:
            kwargs[key] = value
    return cls(**kwargs)


def to_dict(config) -> dict:
    return dataclasses.asdict(config)


def load_config(path, cls=ExperimentConfig):
    path = Path(path)
    try:
        raw = yaml.safe_load(path.read_text()) or {}
    except FileNotFoundError as err:
        raise ConfigError(f"no configuration file {path}") from err
    except yaml.YAMLError as err:
        raise ConfigError(f"{path}: invalid YAML: {err}") from err
    return from_dict(cls, raw, path.name)


def save_config(config, path) -> None:
    Path(path).write_text(yaml.safe_dump(to_dict(config), sort_keys=False))


def with_overrides(config, **sections):
    """``with_overrides(cfg, strategy={"name": "ewc"}, model={"action": "channel"})``."""
    changes = {}
    for name, values in sections.items():
        if values:
            changes[name] = dataclasses.replace(getattr(config, name), **values)
    return dataclasses.replace(config, **changes)
