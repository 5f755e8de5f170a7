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
