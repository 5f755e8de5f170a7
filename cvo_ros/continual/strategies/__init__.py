"""Continual-learning strategies, one short file each; ``STRATEGIES`` maps names to classes.

``make_strategy(config, seed=train.seed)`` builds the one a ``StrategyConfig`` names. "joint" and "scratch"
are not strategies (they change what is trained on, not how): ``cvo_ros.continual.experiment``
runs them.
"""

from __future__ import annotations

from ...config import StrategyConfig
from ...errors import ConfigError
from .base import Strategy
from .derpp import DerPP
from .ewc import EWC
from .lwf import LwF
from .naive import Naive
from .replay import Replay

STRATEGIES = {"naive": Naive, "ewc": EWC, "lwf": LwF, "replay": Replay, "derpp": DerPP}


def make_strategy(config: StrategyConfig, *, seed: int = 0) -> Strategy:
    try:
        cls = STRATEGIES[config.name]
    except KeyError as err:
        raise ConfigError(f"unknown strategy {config.name!r} (known: {', '.join(STRATEGIES)})") from err
    return cls(config, seed=seed)


__all__ = ["STRATEGIES", "Strategy", "Naive", "EWC", "LwF", "Replay", "DerPP", "make_strategy"]
