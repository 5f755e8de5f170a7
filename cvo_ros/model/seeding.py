"""Repeatable draws from torch's default generators, without touching the caller's.

Weight initialisation and dropout take no generator argument: they draw from torch's default
generators. ``torch_seeded(seed)`` seeds those inside a forked state and restores the
caller's afterwards, so a model built or trained inside it does not depend on what ran
before, and leaves nothing behind for what runs after. Everything else that is random
(batch order, augmentation, replay sampling) takes an explicit ``numpy.random.Generator``.
"""

from __future__ import annotations

import contextlib


@contextlib.contextmanager
def torch_seeded(seed: int, device="cpu"):
    """torch's CPU generator (and ``device``'s, when it is a GPU) seeded with ``seed`` inside."""
    import torch

    device = torch.device(device)
    with torch.random.fork_rng(devices=[device] if device.type == "cuda" else []):
        torch.manual_seed(int(seed))
        yield
