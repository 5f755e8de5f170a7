"""The photometric refinement: the colour images settle the translation that depth leaves loose."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from cvo_ros.align.photometric import PhotoOptions, photo_frame, photometric_costs, refine_translation
from cvo_ros.types import Intrinsics

BAG = Path(__file__).resolve().parents[2] / "bags" / "apt_003_s2026"


def textured_wall(shift: float, *, width=160, height=90, depth=1.5):
    """A frontal wall with a smooth random texture, seen from ``shift`` metres to the left."""
    intr = Intrinsics.from_hfov(width, height, 70.0)
    rng = np.random.default_rng(0)
    texture = rng.uniform(0, 255, (40, 400))
    u = np.arange(width)
    x_wall = (u - intr.cx) / intr.fx * depth - shift            # where each column meets the wall (m, right)
    cols = np.clip(((x_wall + 2.0) / 4.0 * 399).astype(int), 0, 399)
    rows = np.clip((np.arange(height) / height * 39).astype(int), 0, 39)
    import cv2

    grey = cv2.GaussianBlur(texture.astype(np.float32), (0, 0), 2.0)[rows][:, cols]
    rgb = np.repeat(grey[..., None], 3, axis=2).astype(np.uint8)
    return rgb, np.full((height, width), depth, np.float32), intr


def test_a_slide_along_a_blank_wall_s_texture_is_found_and_a_right_start_is_kept():
    rgb_a, depth, intr = textured_wall(0.0)
    rgb_b, _, _ = textured_wall(0.04)                          # frame k 4 cm to the left of frame k-1
    prev, curr = photo_frame(rgb_a, depth, intr), photo_frame(rgb_b, depth, intr)
    costs = photometric_costs(prev, curr, [[0.0, y, 0.0] for y in (0.0, 0.02, 0.04, 0.06)])
    assert int(np.argmin(costs)) == 2
    pose, moved = refine_translation(prev, curr, [0.0, -0.03, 0.0, 0.0, 0.0, 0.0])  # depth alone: 7 cm off
    assert moved and abs(pose[1] - 0.04) <= 0.005 and abs(pose[0]) < 1e-9 and pose[2] == 0.0
    kept, moved = refine_translation(prev, curr, [0.0, 0.04, 0.0, 0.0, 0.0, 0.0])
    assert not moved and kept[1] == 0.04
    off, moved = refine_translation(prev, curr, [0.0, -0.03, 0.0, 0.0, 0.0, 0.0], PhotoOptions(enabled=False))
    assert not moved and off[1] == -0.03


def test_on_blank_walls_an_accurate_alignment_is_left_where_it_is():
    """Grey walls with the simulator's sensor noise: a candidate that keeps more points in view
    costs less (a point out of view costs the full truncation, a wrong match only the noise),
    but on the points both poses see it matches no better, so the alignment is not moved
    (without that test, 12 of these 20 had moved by 5 to 19 cm)."""
    from cvo_ros.align import align
    from cvo_ros.sim.noise import depth_noise, rgb_noise
    from scenes import K, pair

    rng = np.random.default_rng(0)
    for _ in range(20):
        delta = np.array([0.2, rng.normal(0, 0.03), rng.normal(0, 0.05)])
        prev, curr = pair((-1.2, -0.5, 0.3), delta)
        a, b = depth_noise(prev, rng), depth_noise(curr, rng)
        grey = np.full(prev.shape + (3,), 128, np.uint8)
        start = align(a, b, K, delta + 0.02).pose
        pose, moved = refine_translation(photo_frame(rgb_noise(grey, rng), a, K),
                                         photo_frame(rgb_noise(grey, rng), b, K), start)
        assert not moved and np.array_equal(pose, start)


def test_on_a_shipped_apartment_the_refined_hybrid_is_several_times_closer_to_the_truth():
    """Turns of the shipped bags where the robot slipped sideways: depth alone left the
    translation centimetres off along the walls."""
    from cvo_ros.model import Estimator, pretrained_path
    from cvo_ros.model.evaluate import native_size, pair_sources

    size = native_size([BAG])
    (_, _, stores, _), = pair_sources([BAG], split="all", sizes=list(dict.fromkeys([(128, 72), size])))
    store, fine = stores[(128, 72)], stores[size]
    losses = {}
    for enabled in (False, True):
        est = Estimator.from_checkpoint(pretrained_path(), mode="hybrid", photo_options=PhotoOptions(enabled=enabled))
        estimates = est.estimate_store(store, align_store=fine)
        delta = np.stack([e.delta for e in estimates])
        losses[enabled] = float(((delta - store.target) ** 2).sum(axis=1).mean())
        assert np.mean([e.verified for e in estimates]) > 0.95
        if enabled:
            assert any(e.photometric for e in estimates) and not all(e.photometric for e in estimates)
    assert losses[True] < 0.4 * losses[False], losses


def test_options_are_checked():
    with pytest.raises(ValueError):
        PhotoOptions(step=0.0)
    with pytest.raises(ValueError):
        photo_frame(np.zeros((10, 20, 3), np.uint8), np.ones((10, 21), np.float32), Intrinsics.from_hfov(21, 10, 70.0))
