"""Checkpoints round-trip, refuse what does not fit, and feed the Estimator."""

from __future__ import annotations

from fractions import Fraction

import numpy as np
import pytest
import torch

from cvo_ros.errors import CheckpointError
from cvo_ros.model import Estimator, PairStore, build_model, load_checkpoint, read_meta, save_checkpoint
from cvo_ros.model.metrics import predict
from cvo_ros.model.synthetic import synthetic_pairs


@pytest.fixture(autouse=True)
def _one_thread():
    torch.set_num_threads(1)


def _weights(model):
    return torch.cat([p.detach().flatten() for p in model.state_dict().values() if p.is_floating_point()])


def test_round_trip_keeps_weights_and_meta(tmp_path):
    model = build_model(64, 32, "channel")
    path = save_checkpoint(tmp_path / "m.pt", model, meta={"val_rmse": {"dx": 0.1, "dy": 0.2, "dyaw": 0.3},
                                                           "trained_on": {"apartments": ["a", "b"]},
                                                           "version": 3, "prior": np.arange(3.0)})
    back, meta = load_checkpoint(path)
    assert torch.equal(_weights(back), _weights(model))
    assert not back.training
    assert meta["width"] == 64 and meta["action"] == "channel" and meta["channels"] == 9
    assert meta["version"] == 3 and meta["prior"] == [0.0, 1.0, 2.0]
    assert meta["normalisation"]["rgb"] == "value / 255"
    assert read_meta(path)["trained_on"] == {"apartments": ["a", "b"]}
    assert [p.name for p in tmp_path.iterdir()] == ["m.pt"]  # the temp file is gone


def test_a_saved_checkpoint_is_on_the_disk_file_and_folder(tmp_path, monkeypatch):
    import os

    synced = []
    fsync = os.fsync
    monkeypatch.setattr(os, "fsync", lambda fd: (synced.append(os.readlink(f"/proc/self/fd/{fd}")), fsync(fd))[1])
    path = save_checkpoint(tmp_path / "m.pt", build_model(32, 16))
    # The file before its rename (its temporary name), then the folder that holds the rename.
    assert len(synced) == 2 and synced[0].endswith(".tmp") and synced[1] == str(tmp_path)
    assert load_checkpoint(path)[1]["width"] == 32


def test_half_precision_file_is_smaller_and_loads_as_float32(tmp_path):
    model = build_model(64, 32)
    full = save_checkpoint(tmp_path / "full.pt", model)
    half = save_checkpoint(tmp_path / "half.pt", model, half=True)
    assert half.stat().st_size < 0.6 * full.stat().st_size
    back, _ = load_checkpoint(half)
    assert all(p.dtype == torch.float32 for p in back.parameters())
    torch.testing.assert_close(_weights(back), _weights(model), atol=2e-3, rtol=1e-3)


def test_unfit_checkpoints_say_why(tmp_path):
    with pytest.raises(CheckpointError, match="no such checkpoint"):
        load_checkpoint(tmp_path / "missing.pt")
    (tmp_path / "junk.pt").write_bytes(b"not a checkpoint")
    with pytest.raises(CheckpointError, match="not a readable checkpoint"):
        load_checkpoint(tmp_path / "junk.pt")
    # A pickle that only unsafe loading would read: one line of reason, no advice to load it so.
    torch.save({"weights": torch.zeros(2), "object": Fraction(1, 3)}, tmp_path / "unsafe.pt")
    with pytest.raises(CheckpointError, match="not a readable checkpoint") as err:
        load_checkpoint(tmp_path / "unsafe.pt")
    assert "\n" not in str(err.value) and "Fraction" in str(err.value)
    assert "weights_only" not in str(err.value) and "safe_globals" not in str(err.value)
    torch.save({"weights": torch.zeros(2)}, tmp_path / "other.pt")
    with pytest.raises(CheckpointError, match="not a cvo_ros checkpoint"):
        load_checkpoint(tmp_path / "other.pt")
    path = save_checkpoint(tmp_path / "m.pt", build_model(64, 32))
    with pytest.raises(CheckpointError, match="width=64"):
        load_checkpoint(path, width=128)
    with pytest.raises(CheckpointError, match="action='none'"):
        load_checkpoint(path, action="channel")
    doc = torch.load(path, weights_only=True)
    doc["version"] = 99
    torch.save(doc, tmp_path / "new.pt")
    with pytest.raises(CheckpointError, match="newer"):
        load_checkpoint(tmp_path / "new.pt")
    doc["version"] = 1
    doc["meta"]["width"] = 128
    torch.save(doc, tmp_path / "wrong.pt")
    with pytest.raises(CheckpointError, match="do not fit"):
        load_checkpoint(tmp_path / "wrong.pt")


@pytest.mark.parametrize("action", ["none", "channel"])
def test_estimator_matches_evaluation_on_the_store(tmp_path, action):
    torch.manual_seed(0)
    pairs = synthetic_pairs(12, width=80, height=40, seed=4)
    path = save_checkpoint(tmp_path / "m.pt", build_model(40, 20, action))
    estimator = Estimator.from_checkpoint(path, action=action)
    model, _ = load_checkpoint(path)
    store = PairStore.from_pairs(pairs, width=40, height=20)
    expected = predict(model, store, batch_size=5)
    one = np.stack([estimator.predict(p.prev, p.curr, p.action) for p in pairs])
    np.testing.assert_allclose(one, expected, atol=1e-5)
    many = estimator.predict_batch([p.prev for p in pairs], [p.curr for p in pairs], [p.action for p in pairs])
    np.testing.assert_allclose(many, expected, atol=1e-5)


def test_estimator_needs_the_action_when_the_model_does(tmp_path):
    pairs = synthetic_pairs(2, width=40, height=20)
    estimator = Estimator(build_model(40, 20, "embedding"), {"width": 40, "height": 20, "action": "embedding"})
    with pytest.raises(ValueError, match="needs the commanded action"):
        estimator.predict(pairs[0].prev, pairs[0].curr, None)
    assert estimator.predict(pairs[0].prev, pairs[0].curr, pairs[0].action).shape == (3,)
    # No validation error recorded: the network's variance is unknown, not made up.
    estimate = estimator.estimate(pairs[0].prev, pairs[0].curr, pairs[0].action)
    assert estimate.source == "network" and not estimate.verified and np.isinf(np.diag(estimate.covariance)).all()
