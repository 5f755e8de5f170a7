"""Sensor noise: Gaussian colour noise, Redwood-like depth noise."""

from __future__ import annotations

import numpy as np

from cvo_ros.sim import noise


def test_rgb_noise_has_the_stated_spread():
    rgb = np.full((60, 80, 3), 128, dtype=np.uint8)
    out = noise.rgb_noise(rgb, np.random.default_rng(0))
    err = out.astype(float) - 128
    assert abs(err.mean()) < 1.0
    assert abs(err.std() / (0.1 * 255) - 1.0) < 0.05
    assert out.dtype == np.uint8 and out.shape == rgb.shape


def test_depth_noise_grows_with_distance_and_is_unbiased():
    rng = np.random.default_rng(1)
    stds = []
    for d in (1.0, 2.0, 4.0):
        # A smooth ramp of depths around d, so that quantisation steps fall everywhere.
        ramp = np.linspace(d, d * 1.05, 100, dtype=np.float32)[None, :].repeat(80, axis=0)
        out = noise.depth_noise(ramp, rng)
        assert not np.isnan(out).any()  # no edges, no holes
        err = out - ramp
        assert abs(err.mean()) < 0.002 * d * d
        stds.append(err.std())
    # Disparity noise: the error grows with the square of the distance.
    assert 2.5 < stds[1] / stds[0] < 5.5 and 2.5 < stds[2] / stds[1] < 5.5
    assert stds[1] < 0.02  # about 5 mm at 2 m


def test_depth_noise_makes_holes_at_edges_and_clips():
    depth = np.full((40, 60), 2.0, dtype=np.float32)
    depth[:, 30:] = 5.0
    out = noise.depth_noise(depth, np.random.default_rng(2))
    holes = np.isnan(out)
    assert holes[:, 29:31].mean() > 0.2
    assert not holes[:, :27].any() and not holes[:, 33:].any()
    far = noise.depth_noise(np.full((10, 10), 30.0, dtype=np.float32), np.random.default_rng(3))
    near = noise.depth_noise(np.full((10, 10), 0.05, dtype=np.float32), np.random.default_rng(3))
    assert np.all(far == noise.MAX_DEPTH) and np.all(near == noise.MIN_DEPTH)
    clean = noise.clip_depth(np.array([[np.nan, 0.01, 3.0, 99.0]], dtype=np.float32))
    assert np.isnan(clean[0, 0]) and clean[0, 1] == noise.MIN_DEPTH and clean[0, 2] == 3.0
    assert clean[0, 3] == noise.MAX_DEPTH


def test_noise_is_deterministic_by_generator():
    depth = np.random.default_rng(0).uniform(0.5, 6, (30, 40)).astype(np.float32)
    a = noise.depth_noise(depth, np.random.default_rng(5))
    b = noise.depth_noise(depth, np.random.default_rng(5))
    c = noise.depth_noise(depth, np.random.default_rng(6))
    assert np.array_equal(a, b, equal_nan=True) and not np.array_equal(a, c, equal_nan=True)


def test_noise_bank_applies_the_same_models():
    bank = noise.NoiseBank(np.random.default_rng(7), size=1 << 16)
    rgb = np.full((60, 80, 3), 128, dtype=np.uint8)
    frames = [bank.rgb(rgb).astype(float) - 128 for _ in range(3)]
    for err in frames:
        assert abs(err.mean()) < 1.0 and abs(err.std() / (0.1 * 255) - 1.0) < 0.05
    assert not np.array_equal(frames[0], frames[1])  # a new window every frame
    stds = []
    for d in (1.0, 2.0, 4.0):
        ramp = np.linspace(d, d * 1.05, 100, dtype=np.float32)[None, :].repeat(80, axis=0)
        err = bank.depth(ramp) - ramp
        assert abs(err.mean()) < 0.002 * d * d
        stds.append(err.std())
    assert 2.5 < stds[1] / stds[0] < 5.5 and 2.5 < stds[2] / stds[1] < 5.5
    step = np.full((40, 60), 2.0, dtype=np.float32)
    step[:, 30:] = 5.0
    holes = np.isnan(bank.depth(step))
    assert holes[:, 29:31].mean() > 0.2 and not holes[:, :27].any()
    # Bigger images than the bank grow it; same seed, same noise.
    big = np.zeros((300, 300, 3), dtype=np.uint8)
    a = noise.NoiseBank(np.random.default_rng(1), size=1000).rgb(big)
    b = noise.NoiseBank(np.random.default_rng(1), size=1000).rgb(big)
    assert np.array_equal(a, b) and a.std() > 5
