"""Geometric labels: verified alignments become labels, anything unverified never does."""

from __future__ import annotations

import numpy as np
import pytest

from cvo_ros import geometry
from cvo_ros.model import Estimator, PairStore
from cvo_ros.model.calibration import Calibration
from cvo_ros.model.labels import Labels, geometric_labels, supervise
from cvo_ros.types import Action, Frame, Pair
from scenes import K, room_depth

MOTIONS = [(0.24, 0.01, 0.02), (0.0, 0.0, 0.5), (0.25, -0.02, -0.03), (0.01, 0.0, -0.5), (0.22, 0.02, 0.0)]
ACTIONS = [Action.FORWARD, Action.LEFT, Action.FORWARD, Action.RIGHT, Action.FORWARD]


def calibration() -> Calibration:
    mean = np.zeros((4, 3))
    mean[Action.FORWARD], mean[Action.LEFT], mean[Action.RIGHT] = (0.25, 0, 0), (0, 0, 0.52), (0, 0, -0.52)
    spread = np.full((4, 3), np.inf)
    spread[1:] = (0.05, 0.07, 0.08)
    return Calibration(np.full((4, 3), np.inf), mean, spread, np.ones(3), 100, "test")


def stream(blank_at: int | None = None) -> PairStore:
    """A drive through the test room; the pair ending at ``blank_at`` sees no valid depth."""
    pose = np.array([-1.4, -0.6, 0.2])
    rgb = np.zeros((K.height, K.width, 3), np.uint8)
    frames = [Frame(stamp=0, rgb=rgb, depth=room_depth(pose), intrinsics=K, pose=pose)]
    pairs = []
    for k, (delta, action) in enumerate(zip(MOTIONS, ACTIONS), start=1):
        pose = geometry.compose(pose, np.asarray(delta))
        depth = np.full((K.height, K.width), np.nan, np.float32) if k == blank_at else room_depth(pose)
        frames.append(Frame(stamp=k, rgb=rgb, depth=depth, intrinsics=K, action=action, pose=pose))
        pairs.append(Pair(frames[-2], frames[-1], action, target=np.asarray(delta, np.float32)))
    return PairStore.from_pairs(pairs, width=K.width, height=K.height)


def test_verified_alignments_become_labels_with_their_covariance():
    store = stream()
    est = Estimator(None, mode="geometric", calibration=calibration())
    labels = geometric_labels(est, store)
    assert labels.share == 1.0
    err = labels.errors(store.target)
    assert err["compared"] == len(MOTIONS)
    assert err["dx"]["median"] < 2e-3 and err["dy"]["median"] < 2e-3 and err["dyaw"]["median"] < 2e-3
    assert np.all(np.linalg.eigvalsh(labels.covariance) > 0)
    trained, _, truth = supervise(store, labels, "geometric")
    np.testing.assert_array_equal(trained.target, labels.delta.astype(np.float32))
    np.testing.assert_array_equal(truth, store.target)


def test_a_pair_that_fails_verification_carries_no_label():
    store = stream(blank_at=3)     # pairs 2 (into the blank frame) and 3 (out of it) cannot align
    labels = geometric_labels(Estimator(None, mode="geometric", calibration=calibration()), store)
    assert list(labels.labelled) == [True, True, False, False, True]
    trained, stats, _ = supervise(store, labels, "geometric")
    assert len(trained) == 3 and stats["labelled"] == 3
    np.testing.assert_array_equal(trained.target, labels.delta[[0, 1, 4]].astype(np.float32))
    weights = labels.weights()
    assert np.all(weights[2:4] == 0) and np.all(weights[[0, 1, 4]] > 0)
    with pytest.raises(ValueError, match="learned"):
        geometric_labels(_learned(), store)


def _learned():
    from cvo_ros.model import build_model

    return Estimator(build_model(40, 20, "channel"), {"width": 40, "height": 20, "action": "channel"})


def test_statistics_and_weights_by_hand():
    delta = np.array([[0.25, 0.0, 0.0], [0.0, 0.0, 0.5], [np.nan] * 3, [0.2, 0.01, 0.0]])
    truth = np.array([[0.24, 0.0, 0.01], [0.0, 0.02, 0.5], [0.1, 0.1, 0.1], [np.nan] * 3])
    variance = np.array([[1e-4, 1e-4, 1e-4], [4e-4, 1e-4, 1e-2], [np.nan] * 3, [1e-8, 1e-4, 1e-4]])
    labels = Labels(delta, np.stack([np.diag(v) for v in variance]))
    doc = labels.errors(truth)
    assert doc["labelled"] == 3 and doc["compared"] == 2 and doc["share"] == 0.75
    assert doc["dx"]["median"] == pytest.approx(0.005) and doc["dy"]["median"] == pytest.approx(0.01)
    # Against the network's error variance: ref / (ref + v), and 1 where the reference is unknown.
    reference = np.array([[1e-4, 3e-4, np.inf], [4e-4, 1e-4, 1e-2], [1e-4] * 3, [1e-4, 1e-4, 1e-4]])
    w = labels.weights(reference)
    np.testing.assert_allclose(w[:, 0], [0.5, 0.5, 0.0, 1e-4 / (1e-4 + 1e-8)], rtol=1e-6)
    np.testing.assert_allclose(w[:, 1], [0.75, 0.5, 0.0, 0.5], rtol=1e-6)
    np.testing.assert_allclose(w[:, 2], [1.0, 0.5, 0.0, 0.5], rtol=1e-6)
    np.testing.assert_array_equal(labels.weights(), [[1] * 3, [1] * 3, [0] * 3, [1] * 3])
    with pytest.raises(ValueError):
        Labels(delta, np.zeros((3, 3, 3)))


def test_streamed_labels_equal_the_stored_ones():
    """The learner labels its pairs from frames streamed off disk; the same pairs in a store give
    the same labels."""
    from cvo_ros.model.labels import stream_labels

    pose = np.array([-1.4, -0.6, 0.2])
    rgb = np.zeros((K.height, K.width, 3), np.uint8)
    frames = [Frame(stamp=0, rgb=rgb, depth=room_depth(pose), intrinsics=K)]
    pairs = []
    for k, (delta, action) in enumerate(zip(MOTIONS, ACTIONS), start=1):
        pose = geometry.compose(pose, np.asarray(delta))
        frames.append(Frame(stamp=k, rgb=rgb, depth=room_depth(pose), intrinsics=K, action=action))
        pairs.append(Pair(frames[-2], frames[-1], action))
    est = Estimator(None, mode="geometric", calibration=calibration())
    streamed = stream_labels(est, iter(pairs))
    stored = geometric_labels(Estimator(None, mode="geometric", calibration=calibration()), stream())
    np.testing.assert_allclose(streamed.delta, stored.delta, atol=1e-6)
    assert streamed.share == 1.0


def test_label_splits_supervises_what_trains_and_leaves_the_test_split_alone():
    from cvo_ros.model.labels import label_splits

    store = stream(blank_at=3)
    est = Estimator(None, mode="geometric", calibration=calibration())
    out, stats = label_splits(est, {"train": store, "val": store, "test": store},
                              {"train": store, "val": store, "test": store}, "geometric")
    assert set(stats) == {"train", "val"} and stats["train"]["labelled"] == 3
    assert len(out["train"]) == len(out["val"]) == 3 and out["test"] is store
