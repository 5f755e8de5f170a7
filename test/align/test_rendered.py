"""The alignment on noise-free renders of a simulated apartment: known motions to mm / mrad, level
or (a hand-held camera) tilted."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cvo_ros import geometry
from cvo_ros.align import align

MOTIONS = [(0.25, 0.0, 0.0), (0.0, 0.0, math.radians(30)), (0.0, 0.0, -math.radians(30)), (0.02, 0.005, 0.017)]


@pytest.fixture(scope="module")
def scene():
    from cvo_ros.sim.episodes import plan_episodes
    from cvo_ros.sim.generate import apartment_streams, build_apartment
    from cvo_ros.sim.noise import clip_depth
    from cvo_ros.sim.render import Renderer, camera_intrinsics
    from cvo_ros.sim.scenes import to_mjcf

    apt = build_apartment(5, 0)
    _, motion, _ = apartment_streams(5, 0)
    poses = np.concatenate([ep.poses for ep in plan_episodes(apt, motion, frames=40, noise=False)])
    w, h = 341, 192
    with Renderer(to_mjcf(apt, width=w, height=h), width=w, height=h) as renderer:
        def depth(pose, tilt=None):
            return clip_depth(renderer.render(pose, tilt)[1])

        pairs = [(depth(start), depth(geometry.compose(start, d)), d) for start in poses[[3, 17, 31]] for d in MOTIONS]
        # A hand-held camera's steps: frame k also raised 2 cm, rolled and pitched a degree.
        tilted = [(depth(start), depth(geometry.compose(start, HANDHELD), TILT)) for start in poses[::3]]
    return camera_intrinsics(w, h), pairs, tilted


HANDHELD = (0.02, 0.005, 0.017)
TILT = (0.02, 0.015, 0.02)  # dz (m), roll, pitch (rad; camera_axes: pitch up): the alignment's (dz, roll, -pitch)


def test_known_motions_are_recovered_on_rendered_pairs(scene):
    intrinsics, pairs, _ = scene
    errors = []
    for prev, curr, delta in pairs:
        result = align(prev, curr, intrinsics, np.asarray(delta) + (0.03, -0.03, 0.06))
        if result.converged and not result.degenerate:
            errors.append(result.delta - delta)
    errors = np.abs(np.array(errors))
    # Most of these views see enough structure; on them the error is at the millimetre level.
    assert len(errors) >= 0.9 * len(pairs)
    assert np.median(errors[:, :2]) < 1e-3 and np.median(errors[:, 2]) < 1e-3, np.median(errors, 0)
    assert np.percentile(errors[:, :2], 75) < 2e-3 and errors[:, 2].max() < 2e-3, errors


def test_a_tilted_hand_held_step_is_recovered_with_the_tilt_free_and_not_without(scene):
    intrinsics, _, tilted = scene
    truth = np.array([*HANDHELD, TILT[0], TILT[1], -TILT[2]])
    free, level = [], []
    for prev, curr in tilted:
        result = align(prev, curr, intrinsics, (0.0, 0.0, 0.0), free_tilt=True)
        if result.converged and not result.degenerate:
            free.append(result.pose - truth)
            level.append(align(prev, curr, intrinsics, (0.0, 0.0, 0.0)).delta - HANDHELD)
    free, level = np.abs(np.array(free)), np.abs(np.array(level))
    assert len(free) >= 0.8 * len(tilted), len(free)
    # The planar step to a millimetre or so, and the tilt itself on most views (a view of one
    # wall does not see its height or roll: the tilt's prior holds them).
    assert np.median(free[:, :3], axis=0).max() < 1e-3, np.median(free, axis=0)
    assert np.median(free[:, 3:], axis=0).max() < 2e-3, np.median(free, axis=0)
    # Held level, the same pairs come out several times worse.
    assert np.median(level[:, :2]) > 5 * np.median(free[:, :2]), (np.median(level, axis=0), np.median(free, axis=0))
