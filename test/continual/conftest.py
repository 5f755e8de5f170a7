"""Fixtures of the continual tests: tiny synthetic apartments, shared by the whole session."""

from __future__ import annotations

import pytest
import torch

W, H = 32, 16


@pytest.fixture(autouse=True)
def _one_thread():
    torch.set_num_threads(1)


def make_apartments(n: int = 3, *, train: int = 32, val: int = 8, test: int = 8) -> dict:
    """``{apt_id: {"train", "val", "test"}}`` synthetic PairStores, a different texture each."""
    import numpy as np

    from cvo_ros.model.synthetic import synthetic_store

    out = {}
    for i in range(n):
        apt = f"apt_{i:03d}"
        stores = {}
        for j, (split, size) in enumerate((("train", train), ("val", val), ("test", test))):
            s = synthetic_store(size, width=W, height=H, seed=100 * i + j, scene=apt)
            s.scene = np.array([apt] * len(s))
            stores[split] = s
        out[apt] = stores
    return out


@pytest.fixture(scope="session")
def apartments():
    return make_apartments()
