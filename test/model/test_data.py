"""PairStore: building from pairs, batches, augmentations, subset / concat, files."""

from __future__ import annotations

import dataclasses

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
    # An empty split knows no camera: concatenated first, it once left `cvo eval --split all`
    # without intrinsics (an apartment of two episodes, one of them its test split).
    assert store.intrinsics is not None
    joined = PairStore.concat([PairStore.empty(width=20, height=10), store])
    assert joined.intrinsics == store.intrinsics and len(joined) == len(store)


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


# -- shards: the same store with its frames on disk --------------------------------------------
def _same_batch(a, b) -> bool:
    return all(torch.equal(getattr(a, n), getattr(b, n)) for n in ("x", "action", "target"))


def test_a_shard_streams_the_batches_the_store_in_memory_makes(tmp_path, pairs):
    from cvo_ros.model.shards import Frames

    store = PairStore.from_pairs(pairs, width=20, height=10)
    shard = PairStore.open(store.save_shard(tmp_path / "s"))
    assert shard.streamed and isinstance(shard.rgb, Frames) and not store.streamed
    assert shard.resident_bytes < store.resident_bytes / 5            # the frames stay on disk
    assert shard.nbytes == store.nbytes and shard.intrinsics == store.intrinsics
    idx = np.random.default_rng(0).permutation(len(store))[:12]
    assert _same_batch(shard.batch(idx, augment=np.random.default_rng(3)),
                       store.batch(idx, augment=np.random.default_rng(3)))
    np.testing.assert_array_equal(np.asarray(shard.rgb), store.rgb)
    np.testing.assert_array_equal(shard.in_memory().depth, store.depth)
    sub = shard.subset([4, 2])                                          # a subset is read into memory
    assert not sub.streamed and _same_batch(sub.batch([0, 1]), store.subset([4, 2]).batch([0, 1]))


def test_concatenated_shards_read_across_pieces_without_a_copy(tmp_path, pairs):
    a = PairStore.from_pairs(pairs[:10], width=20, height=10)
    b = PairStore.from_pairs(pairs[10:], width=20, height=10)
    sa, sb = PairStore.open(a.save_shard(tmp_path / "a")), PairStore.open(b.save_shard(tmp_path / "b"))
    streamed = PairStore.concat([sa, b, sb])                           # shards and memory mixed
    memory = PairStore.concat([a, b, b])
    assert streamed.streamed and len(streamed.rgb.parts) == 3 and streamed.resident_bytes < memory.resident_bytes
    idx = np.random.default_rng(1).permutation(len(memory))
    assert _same_batch(streamed.batch(idx), memory.batch(idx))
    view = streamed.take(idx[:5])                                     # pairs only: frames shared
    assert view.rgb is streamed.rgb and _same_batch(view.batch(range(5)), memory.batch(idx[:5]))
    assert streamed.rgb[-1].shape == (10, 20, 3) and streamed.rgb[2:4].shape == (2, 10, 20, 3)
    with pytest.raises(IndexError):
        streamed.rgb[np.array([len(streamed.rgb)])]


def test_a_truncated_shard_is_refused(tmp_path, pairs):
    from cvo_ros.model.shards import RGB_FILE

    folder = PairStore.from_pairs(pairs, width=20, height=10).save_shard(tmp_path / "s")
    with open(folder / RGB_FILE, "r+b") as f:
        f.truncate(100)
    with pytest.raises(DatasetError, match="bytes"):
        PairStore.open(folder)


def test_a_read_the_system_cuts_short_goes_on_where_it_stopped(tmp_path, pairs, monkeypatch):
    """Linux reads at most 2 GiB - 4 KiB a call: a split or a replay memory larger than that,
    read whole (``--in-memory``, ``PairStore.save``), had failed as a short read."""
    import os

    from cvo_ros.model import shards

    store = PairStore.from_pairs(pairs, width=20, height=10)
    shard = PairStore.open(store.save_shard(tmp_path / "s"))
    preadv = os.preadv

    def at_most_1000_bytes(fd, buffers, offset):
        return preadv(fd, [memoryview(buffers[0])[:1000]], offset)

    monkeypatch.setattr(shards.os, "preadv", at_most_1000_bytes)
    np.testing.assert_array_equal(np.asarray(shard.rgb), store.rgb)


def test_a_killed_writer_s_half_shard_goes_and_a_live_one_s_stays(tmp_path, pairs):
    import subprocess

    dead = subprocess.Popen(["true"])  # a writer that is gone
    dead.wait()
    live = subprocess.Popen(["sleep", "60"])  # another run writing into the same cache
    try:
        left = [tmp_path / f".tmp-train-{dead.pid}", tmp_path / f".old-train-{dead.pid}"]
        working = tmp_path / f".tmp-train-{live.pid}"
        for folder in left + [working]:
            folder.mkdir()
            (folder / "rgb.u8").write_bytes(b"x" * 100)
        PairStore.from_pairs(pairs, width=20, height=10).save_shard(tmp_path / "train")
        assert not any(f.exists() for f in left) and working.exists() and (tmp_path / "train").exists()
    finally:
        live.kill()
        live.wait()


def test_load_apartments_builds_shards_once_and_streams_them(tmp_path):
    import os

    from cvo_ros.model.data import load_apartments, shard_folder
    from cvo_ros.model.synthetic import write_synthetic_dataset

    dataset = write_synthetic_dataset(tmp_path / "data", apartments=1, pairs=40, width=32, height=16, seed=4)
    plain = load_apartments(dataset, ["apt_000"], width=32, height=16)["apt_000"]
    cached = load_apartments(dataset, ["apt_000"], width=32, height=16, cache_dir=tmp_path / "cache")["apt_000"]
    folder = shard_folder(tmp_path / "cache", "apt_000", width=32, height=16)
    stamp = os.stat(folder / "train" / "pairs.npz").st_mtime_ns
    again = load_apartments(dataset, ["apt_000"], width=32, height=16, cache_dir=tmp_path / "cache")["apt_000"]
    assert os.stat(folder / "train" / "pairs.npz").st_mtime_ns == stamp   # built once
    for split in ("train", "val", "test"):
        assert cached[split].streamed and again[split].streamed and not plain[split].streamed
        assert len(cached[split]) == len(plain[split]) > 0
        assert (cached[split].scene == "apt_000").all()
        idx = np.arange(len(plain[split]))
        assert _same_batch(again[split].batch(idx), plain[split].batch(idx))
    memory = load_apartments(dataset, ["apt_000"], width=32, height=16, cache_dir=tmp_path / "cache",
                             in_memory=True)["apt_000"]
    assert not memory["train"].streamed
    # Another bag in its place with older times (cp -p, rsync -a): the shards are built again.
    import shutil

    other = write_synthetic_dataset(tmp_path / "other", apartments=1, pairs=20, width=32, height=16, seed=5)
    bag = dataset.bag_path("apt_000")
    shutil.rmtree(bag)
    shutil.copytree(other.bag_path("apt_000"), bag)
    for f in [*bag.rglob("*"), bag]:
        os.utime(f, ns=(1, 1))
    replaced = load_apartments(dataset, ["apt_000"], width=32, height=16, cache_dir=tmp_path / "cache")["apt_000"]
    assert sum(map(len, replaced.values())) < sum(map(len, again.values()))


def test_loss_weights_follow_their_pairs_everywhere(tmp_path, pairs):
    """Geometric labels weigh the loss by their confidence: the weights go with each pair through
    subsets, concatenation, files, shards and batches, and a store without them weighs 1."""
    from cvo_ros.continual.trainer import pose_loss

    store = PairStore.from_pairs(pairs, width=20, height=10)
    weight = np.arange(90, dtype=np.float32).reshape(30, 3) / 10
    weighted = dataclasses.replace(store, weight=weight)
    np.testing.assert_array_equal(weighted.subset([5, 2]).weight, weight[[5, 2]])
    np.testing.assert_array_equal(weighted.take([7]).weight, weight[[7]])
    both = PairStore.concat([weighted.subset([0]), store.subset([1])])
    np.testing.assert_array_equal(both.weight, [weight[0], [1, 1, 1]])
    assert PairStore.concat([store, store]).weight is None
    np.testing.assert_array_equal(PairStore.load(weighted.save(tmp_path / "w.npz")).weight, weight)
    assert PairStore.load(store.save(tmp_path / "s.npz")).weight is None
    np.testing.assert_array_equal(PairStore.open(weighted.save_shard(tmp_path / "shard")).weight, weight)
    batch = weighted.batch([3, 4], augment=np.random.default_rng(0))
    np.testing.assert_array_equal(batch.weight.numpy(), weight[[3, 4]])
    assert store.batch([3]).weight is None
    assert Batch.cat(store.batch([0]), weighted.batch([1])).weight.tolist() == [[1, 1, 1], weight[1].tolist()]
    with pytest.raises(DatasetError, match="weight"):
        dataclasses.replace(store, weight=weight[:3])

    out, target = torch.zeros(2, 3), torch.tensor([[1.0, 2.0, 3.0], [1.0, 1.0, 1.0]])
    assert float(pose_loss(out, target)) == pytest.approx((14 + 3) / 2)
    w = torch.tensor([[1.0, 0.5, 0.0], [2.0, 2.0, 2.0]])
    assert float(pose_loss(out, target, w)) == pytest.approx((1 + 2 + 6) / 2)
