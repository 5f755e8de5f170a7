"""PairStore: building from pairs, batches, augmentations, subset / concat, files."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from cvo_ros.errors import DatasetError
from cvo_ros.geometry import inverse
from cvo_ros.model import Batch, PairStore
from cvo_ros.model.preprocess import pack, prepare_frame
from cvo_ros.model.synthetic import synthetic_pairs
from cvo_ros.types import Action


@pytest.fixture(scope="module")
def pairs():
    return synthetic_pairs(30, width=40, height=20, seed=2, episode_length=10)


def test_from_pairs_shares_frames_and_resizes(pairs):
    store = PairStore.from_pairs(pairs, width=20, height=10)
    assert len(store) == 30
    assert store.frames == 33  # three episodes of 10 pairs: 11 frames each
    assert store.rgb.shape == (33, 10, 20, 3) and store.rgb.dtype == np.uint8
    assert store.depth.dtype == np.uint16
    assert store.intrinsics.width == 20 and store.intrinsics.fx == pytest.approx(pairs[0].curr.intrinsics.fx / 2)
    np.testing.assert_array_equal(store.prev[1:10], store.curr[:9])
    assert store.episode.tolist() == [p.episode for p in pairs]
    np.testing.assert_allclose(store.target, np.stack([p.target for p in pairs]), rtol=1e-6)


def test_batch_equals_packing_the_frames(pairs):
    store = PairStore.from_pairs(pairs, width=40, height=20)
    batch = store.batch([3, 17])
    assert batch.x.shape == (2, 8, 20, 40) and batch.action.dtype == torch.long
    p = pairs[17]
    a = prepare_frame(p.prev.rgb, p.prev.depth, width=40, height=20)
    b = prepare_frame(p.curr.rgb, p.curr.depth, width=40, height=20)
    expected = pack(a[0][None], a[1][None], b[0][None], b[1][None])
    torch.testing.assert_close(batch.x[1:], expected, rtol=0, atol=0)
    assert batch.action[1].item() == int(p.action)


def test_mirror_and_swap_augmentations(pairs):
    store = PairStore.from_pairs(pairs, width=40, height=20)
    turns = np.flatnonzero(np.isin(store.action, [Action.LEFT, Action.RIGHT]))
    assert len(turns)
    plain = store.batch(turns)
    mirrored = store.batch(turns, augment=np.random.default_rng(0), mirror_p=1.0, swap_p=0.0)
    torch.testing.assert_close(mirrored.x, plain.x.flip(-1))
    torch.testing.assert_close(mirrored.target[:, 0], plain.target[:, 0])
    torch.testing.assert_close(mirrored.target[:, 1:], -plain.target[:, 1:])
    assert ((plain.action + mirrored.action) == 5).all()  # left (2) <-> right (3)
    swapped = store.batch(turns, augment=np.random.default_rng(0), mirror_p=0.0, swap_p=1.0)
    torch.testing.assert_close(swapped.x[:, :4], plain.x[:, 4:])
    np.testing.assert_allclose(swapped.target.numpy(), inverse(plain.target.numpy()), atol=1e-6)
    forward = np.flatnonzero(store.action == Action.FORWARD)
    untouched = store.batch(forward, augment=np.random.default_rng(0), mirror_p=0.0, swap_p=1.0)
    torch.testing.assert_close(untouched.x, store.batch(forward).x)


def test_subset_compacts_frames_and_concat_offsets(pairs):
    store = PairStore.from_pairs(pairs, width=20, height=10)
    sub = store.subset([25, 0])
    assert len(sub) == 2 and sub.frames == 4
    torch.testing.assert_close(sub.batch([0, 1]).x, store.batch([25, 0]).x)
    both = PairStore.concat([sub, store])
    assert len(both) == 32 and both.frames == 37
    torch.testing.assert_close(both.batch([2, 31]).x, store.batch([0, 29]).x)
    with pytest.raises(DatasetError, match="resolution"):
        PairStore.concat([sub, PairStore.from_pairs(pairs[:2], width=10, height=5)])


def test_save_load_round_trip(tmp_path, pairs):
    store = PairStore.from_pairs(pairs, width=20, height=10)
    path = store.save(tmp_path / "s.npz")
    back = PairStore.load(path)
    for name in ("rgb", "depth", "prev", "curr", "action", "target", "collision", "episode", "scene"):
        np.testing.assert_array_equal(getattr(back, name), getattr(store, name))
    assert back.intrinsics == store.intrinsics
    (tmp_path / "bad.npz").write_bytes(b"nope")
    with pytest.raises(DatasetError, match="not a pair store"):
        PairStore.load(tmp_path / "bad.npz")


def test_batch_cat_fills_optional_fields(pairs):
    store = PairStore.from_pairs(pairs, width=20, height=10)
    a = store.batch([0, 1])
    b = store.batch([2])
    b.stored = torch.ones(1, 3)
    b.is_memory = torch.ones(1, dtype=torch.bool)
    c = Batch.cat(a, b)
    assert len(c) == 3
    assert torch.isnan(c.stored[:2]).all() and c.stored[2].eq(1).all()
    assert c.is_memory.tolist() == [False, False, True]


def test_empty_store():
    store = PairStore.empty(width=8, height=4)
    assert len(store) == 0 and store.rgb.shape == (0, 4, 8, 3)
