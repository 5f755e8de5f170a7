"""Motion: actuation noise against its model, and collisions without sliding."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cvo_ros import geometry
from cvo_ros.sim.generate import apartment_streams, build_apartment
from cvo_ros.sim.episodes import plan_episodes
from cvo_ros.sim.motion import (AGENT_RADIUS, LINEAR_NOISE, NOISE_MULTIPLIER, ROTATIONAL_NOISE, clearance,
                                commanded_displacement, noisy_displacement, step, truncated_normal)
from cvo_ros.types import Action

N = 6000
# Std of a normal truncated at +-3 sigma, in units of sigma.
TRUNC_STD = math.sqrt(1.0 - 6.0 * math.exp(-4.5) / math.sqrt(2 * math.pi) / math.erf(3 / math.sqrt(2)))


def test_truncated_normal_bounds_and_spread():
    x = truncated_normal(np.random.default_rng(0), 1.0, 2.0, size=50000)
    assert np.all(np.abs(x - 1.0) <= 6.0)
    assert abs(x.mean() - 1.0) < 4 * 2.0 / math.sqrt(len(x))
    assert abs(x.std() / 2.0 - TRUNC_STD) < 0.01


@pytest.mark.parametrize("action", [Action.FORWARD, Action.LEFT, Action.RIGHT])
def test_actual_minus_commanded_follows_the_noise_model(action):
    """Over N steps: mean within 4 standard errors, std within 5 %, never beyond 3 sigma."""
    rng = np.random.default_rng(int(action))
    err = np.array([noisy_displacement(action, rng) for _ in range(N)]) - commanded_displacement(action)
    model = LINEAR_NOISE if action == Action.FORWARD else ROTATIONAL_NOISE
    turn_sign = -1.0 if action == Action.RIGHT else 1.0
    # (component, gaussian, sign): forward along x, perpendicular to the right (-y), rotation
    # signed by the commanded turn.
    for col, g, sign in ((0, model.forward, 1.0), (1, model.perpendicular, -1.0), (2, model.rotation, turn_sign)):
        sigma = NOISE_MULTIPLIER * g.sigma
        mean = sign * NOISE_MULTIPLIER * g.mean
        assert abs(err[:, col].mean() - mean) < 4 * sigma / math.sqrt(N), (col, err[:, col].mean(), mean)
        assert abs(err[:, col].std() / (sigma * TRUNC_STD) - 1.0) < 0.05, (col, err[:, col].std(), sigma)
        assert np.all(np.abs(err[:, col] - mean) <= 3 * sigma + 1e-12)


def test_step_in_open_space_moves_exactly_as_intended():
    rng = np.random.default_rng(1)
    pose = np.array([1.0, -2.0, 0.7])
    for action in (Action.FORWARD, Action.LEFT, Action.RIGHT):
        r = step(pose, action, np.zeros((0, 4)), rng)
        assert not r.collision
        assert np.allclose(geometry.relative(pose, r.pose), r.intended)


def test_blocked_forward_step_stops_at_contact_and_is_flagged():
    wall = np.array([[1.0, 0.0, 0.05, 2.0]])  # a wall whose face is at x = 0.95
    pose = np.array([0.65, 0.0, 0.0])         # 0.30 m from the face: a 0.25 m step would reach 0.05
    r = step(pose, Action.FORWARD, wall, None)
    assert r.collision
    moved = r.pose[0] - pose[0]
    assert 0.0 < moved < 0.25
    assert clearance(r.pose[:2], wall) == pytest.approx(AGENT_RADIUS, abs=1e-3)
    assert clearance(r.pose[:2], wall) >= AGENT_RADIUS
    # The rotation still happens, with noise too.
    r2 = step(pose, Action.FORWARD, wall, np.random.default_rng(0))
    assert r2.collision and r2.pose[2] == pytest.approx(float(geometry.wrap_angle(pose[2] + r2.intended[2])))
    free = step(np.array([0.0, 0.0, 0.0]), Action.FORWARD, wall, None)
    assert not free.collision and free.pose[0] == pytest.approx(0.25)


def test_walks_never_come_closer_than_the_radius():
    apt = build_apartment(4, 1)
    _, motion, _ = apartment_streams(4, 1)
    episodes = plan_episodes(apt, motion, frames=400)
    assert sum(e.frames for e in episodes) == 400
    fp = apt.footprints
    poses = np.concatenate([e.poses for e in episodes])
    assert clearance(poses[:, :2], fp).min() >= AGENT_RADIUS
    collisions = 0
    for e in episodes:
        d = geometry.displacements(e.poses)
        moved, aimed = np.hypot(d[:, 0], d[:, 1]), np.hypot(e.intended[:, 0], e.intended[:, 1])
        # A blocked step moves less than it aimed for; a free one exactly as far, and turns as aimed.
        assert np.all(moved[e.collisions] < aimed[e.collisions])
        assert np.allclose(d[~e.collisions], e.intended[~e.collisions])
        assert np.allclose(d[:, 2], geometry.wrap_angle(e.intended[:, 2]))
        collisions += int(e.collisions.sum())
        # Free forward steps move a quarter metre give or take the noise (3 sigma).
        fwd = (e.actions == Action.FORWARD) & ~e.collisions
        assert np.all(np.abs(d[fwd, 0] - 0.25) <= 0.5 * (LINEAR_NOISE.forward.mean + 3 * LINEAR_NOISE.forward.sigma) + 1e-9)
    assert collisions > 0  # doors are narrow enough for the noisy oracle to touch them
