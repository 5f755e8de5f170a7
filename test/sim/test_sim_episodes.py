"""Episodes: exact frame budgets, no pair-less episodes, lengths that split well."""

from __future__ import annotations

import numpy as np
import pytest

from cvo_ros.sim.episodes import MAX_STEPS, plan_episodes
from cvo_ros.sim.generate import apartment_streams, build_apartment
from cvo_ros.types import Action


@pytest.mark.parametrize("frames", [2, 3, 5, 9, 33])
def test_frame_budget_is_met_exactly_with_at_least_one_pair_per_episode(frames):
    for index in range(2):
        _, motion, _ = apartment_streams(1, index)
        episodes = plan_episodes(build_apartment(1, index), motion, frames=frames)
        assert sum(e.frames for e in episodes) == frames
        assert all(e.frames >= 2 for e in episodes)


def test_episodes_are_long_enough_and_balanced():
    _, motion, _ = apartment_streams(2, 0)
    episodes = plan_episodes(build_apartment(2, 0), motion, frames=400)
    lengths = np.array([e.frames for e in episodes[:-1]])  # the last one is cut to fit
    assert np.median(lengths) >= 15 and lengths.max() <= MAX_STEPS + 1
    actions = np.concatenate([e.actions for e in episodes])
    forward = np.mean(actions == Action.FORWARD)
    assert 0.4 < forward < 0.75  # the paper's mix is about 57 % forward
    assert abs(np.mean(actions == Action.LEFT) - np.mean(actions == Action.RIGHT)) < 0.15
    assert not np.any(actions == Action.STOP)  # STOP ends an episode without a frame
