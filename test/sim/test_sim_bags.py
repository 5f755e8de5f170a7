"""bags/: the committed sample data set is what the simulator makes, and small."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from cvo_ros.bagio import iter_pairs, read_frames
from cvo_ros.dataset import load_dataset
from cvo_ros.sim.episodes import plan_episodes
from cvo_ros.sim.generate import apartment_streams, build_apartment

BAGS = Path(__file__).resolve().parents[2] / "bags"


@pytest.fixture(scope="module")
def data():
    if not (BAGS / "dataset.yaml").exists():
        pytest.skip("bags/ not generated")
    return load_dataset(BAGS)


def test_bags_are_small_and_complete(data):
    size = sum(f.stat().st_size for f in BAGS.rglob("*") if f.is_file())
    assert size <= 25e6
    assert len(data.apartments) >= 4 and data.held_out == ()
    assert (data.width, data.height, data.seed) == (341, 192, 2026)
    assert all(a.frames >= 150 for a in data.apartments)


def test_bags_match_the_generator(data):
    """The walk is pure numpy: re-planning apartment 0 gives the poses stored in its bag."""
    apt = data.apartments[0]
    frames = list(read_frames(data.bag_path(apt.id)))
    assert len(frames) == apt.frames and {f.scene for f in frames} == {apt.id}
    assert frames[0].rgb.shape == (192, 341, 3)
    _, motion, _ = apartment_streams(data.seed, 0)
    episodes = plan_episodes(build_apartment(data.seed, 0), motion, frames=apt.frames)
    assert len(episodes) == apt.episodes
    poses = np.concatenate([e.poses for e in episodes])
    assert np.allclose(np.stack([f.pose for f in frames]), poses, atol=1e-6)
    pairs = list(iter_pairs(frames))
    assert sum(p.collision for p in pairs) == apt.stats["total"]["collisions"]


def test_a_hand_held_camera_wobbles_as_one_does_and_the_ground_truth_stays_planar(tmp_path):
    import math

    from cvo_ros.sim.generate import WOBBLE_SPREAD, handheld_bag, wobble

    tilts = wobble(np.random.default_rng(0), 4000)
    assert np.array_equal(tilts, wobble(np.random.default_rng(0), 4000))
    assert np.allclose(tilts.std(axis=0), WOBBLE_SPREAD, rtol=0.25)
    # Between frames: about 1.3 cm and half a degree, as real hand-held RGB-D at 6 Hz.
    steps = np.sqrt(np.mean(np.diff(tilts, axis=0) ** 2, axis=0))
    assert 0.01 < steps[0] < 0.017 and all(math.radians(0.35) < v < math.radians(0.7) for v in steps[1:]), steps

    level, tilted = ([f for f in read_frames(handheld_bag(tmp_path / name, seed=3, frames=12, width=64, height=36,
                                                          noise=False, wobble_camera=w), pair_all=True)]
                     for name, w in (("level", False), ("tilted", True)))
    assert len(level) == len(tilted) == 12
    for a, b in zip(level, tilted):
        assert np.array_equal(a.pose, b.pose)          # the base's planar pose: what odometry estimates
        assert not np.allclose(a.depth, b.depth, equal_nan=True)
