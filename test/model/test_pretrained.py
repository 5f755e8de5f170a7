"""The shipped pretrained checkpoint: present, small, loadable, and what the demo expects."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import torch

from cvo_ros.config import ExperimentConfig, from_dict, load_config
from cvo_ros.model import Estimator, pretrained_path, read_meta
from cvo_ros.model.synthetic import synthetic_pairs


def test_pretrained_checkpoint_fits_the_demo():
    torch.set_num_threads(1)
    path = pretrained_path()
    assert path.stat().st_size <= 16 * 2**20
    meta = read_meta(path)
    # It is `cvo train config/train_joint_warped.yaml`, calibrated and saved with --half: the
    # action-channel joint model with the warped input.
    config = load_config(path.parents[2] / "config" / "train_joint_warped.yaml")
    assert (meta["width"], meta["height"], meta["action"], meta["input"]) == (
        config.model.width, config.model.height, "channel", "warped")
    # Settings added since it was trained take their defaults: the file it was trained with, but
    # for how many threads ran it.
    assert meta["trained_on"]["seed"] == config.data.seed
    trained = from_dict(ExperimentConfig, meta["config"])
    assert replace(trained, train=replace(trained.train, threads=config.train.threads)) == config
    assert set(meta["val_rmse"]) == {"dx", "dy", "dyaw"}
    estimator = Estimator.from_checkpoint(path)
    assert all(p.dtype == torch.float32 for p in estimator.model.parameters())
    # Frames at the camera resolution are resized by the estimator itself.
    pair = synthetic_pairs(1, width=341, height=192)[0]
    d = estimator.predict(pair.prev, pair.curr, pair.action)
    assert d.shape == (3,) and np.isfinite(d).all()
