"""Naive finetuning: train on each new apartment with the plain pose loss, nothing else."""

from __future__ import annotations

from .base import Strategy


class Naive(Strategy):
    """The lower bound of continual learning: the base hooks unchanged."""

    name = "naive"
