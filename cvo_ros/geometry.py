"""Planar rigid motion in REP-103 (x forward, y left, yaw counter-clockwise), numpy only.

A pose or a displacement is an array ``(..., 3)`` of ``(x, y, yaw)``; every function works on
one pose or on stacks of them. ``relative(a, b)`` is the displacement the network predicts:
pose ``b`` expressed in the frame of pose ``a``. ``planar_covariance`` lifts the planar
variances to the 6 x 6 (x, y, z, roll, pitch, yaw) covariance ROS messages carry.
"""

from __future__ import annotations

import numpy as np


def wrap_angle(angle):
    """Angles mapped to [-pi, pi)."""
    return (np.asarray(angle) + np.pi) % (2.0 * np.pi) - np.pi


def _split(p):
    p = np.asarray(p, dtype=np.float64)
    if p.shape[-1] != 3:
        raise ValueError(f"expected (..., 3) poses, got shape {p.shape}")
    return p[..., 0], p[..., 1], p[..., 2]


def relative(a, b) -> np.ndarray:
    """Pose ``b`` in the frame of pose ``a``: the displacement from ``a`` to ``b``."""
    ax, ay, ayaw = _split(a)
    bx, by, byaw = _split(b)
    c, s = np.cos(ayaw), np.sin(ayaw)
    ex, ey = bx - ax, by - ay
    return np.stack([c * ex + s * ey, -s * ex + c * ey, wrap_angle(byaw - ayaw)], axis=-1)


def compose(a, d) -> np.ndarray:
    """The pose reached by applying displacement ``d`` (in ``a``'s frame) to pose ``a``."""
    ax, ay, ayaw = _split(a)
    dx, dy, dyaw = _split(d)
    c, s = np.cos(ayaw), np.sin(ayaw)
    return np.stack([ax + c * dx - s * dy, ay + s * dx + c * dy, wrap_angle(ayaw + dyaw)], axis=-1)


def inverse(d) -> np.ndarray:
    """The displacement that undoes ``d``: ``compose(compose(a, d), inverse(d)) == a``."""
    dx, dy, dyaw = _split(d)
    c, s = np.cos(dyaw), np.sin(dyaw)
    return np.stack([-c * dx - s * dy, s * dx - c * dy, wrap_angle(-dyaw)], axis=-1)


def integrate(deltas, start=(0.0, 0.0, 0.0)) -> np.ndarray:
    """The trajectory ``(N + 1, 3)`` that starts at ``start`` and follows ``deltas (N, 3)``."""
    deltas = np.asarray(deltas, dtype=np.float64).reshape(-1, 3)
    poses = np.empty((len(deltas) + 1, 3))
    poses[0] = start
    for k, d in enumerate(deltas):
        poses[k + 1] = compose(poses[k], d)
    return poses


def displacements(poses) -> np.ndarray:
    """The displacements ``(N - 1, 3)`` between consecutive poses ``(N, 3)``."""
    poses = np.asarray(poses, dtype=np.float64)
    return relative(poses[:-1], poses[1:])


def habitat_to_rep103(d_habitat) -> np.ndarray:
    """Habitat's ``(dz, dx, dyaw)`` (z backward, x right) as REP-103 ``(dx, dy, dyaw)``."""
    dz, dx, dyaw = _split(d_habitat)
    return np.stack([-dz, -dx, dyaw], axis=-1)


def rep103_to_habitat(d) -> np.ndarray:
    """REP-103 ``(dx, dy, dyaw)`` as Habitat's ``(dz, dx, dyaw)``."""
    x, y, yaw = _split(d)
    return np.stack([-x, -y, yaw], axis=-1)


def yaw_to_quaternion(yaw) -> np.ndarray:
    """Quaternions ``(..., 4)`` as ``(x, y, z, w)`` of rotations by ``yaw`` about z."""
    half = np.asarray(yaw, dtype=np.float64) / 2.0
    zeros = np.zeros_like(half)
    return np.stack([zeros, zeros, np.sin(half), np.cos(half)], axis=-1)


def quaternion_to_yaw(x, y, z, w):
    """The yaw of a quaternion (the rotation about z of its z-y-x Euler decomposition)."""
    return np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


# A planar estimate says nothing about z, roll and pitch: those axes get a variance so large
# that a fusing filter (robot_localization, a pose graph) ignores them, rather than a tiny one
# that would claim they are known exactly.
UNKNOWN_VARIANCE = 1e6


def planar_covariance(covariance) -> np.ndarray:
    """The ``float64 (6, 6)`` covariance of (x, y, z, roll, pitch, yaw) from a planar one:
    variances ``(3,)`` or a covariance ``(3, 3)`` of (x, y, yaw). z, roll and pitch, and any
    planar component whose variance is not finite, get ``UNKNOWN_VARIANCE`` (and no
    correlation). Row-major ``.ravel()`` is a message's ``covariance`` field."""
    c = np.asarray(covariance, dtype=np.float64)
    c = np.diag(c.reshape(3)) if c.size == 3 else c.reshape(3, 3)
    known = np.isfinite(np.diag(c))
    c = np.where(np.outer(known, known) & np.isfinite(c), c, 0.0)
    c[~known, ~known] = UNKNOWN_VARIANCE
    out = np.diag([0.0, 0.0, UNKNOWN_VARIANCE, UNKNOWN_VARIANCE, UNKNOWN_VARIANCE, 0.0])
    idx = np.array([0, 1, 5])
    out[np.ix_(idx, idx)] = c
    return out


def compose_covariance(pose, delta, pose_covariance, delta_covariance) -> np.ndarray:
    """The covariance (3, 3) of ``compose(pose, delta)``, to first order, from independent
    covariances of the pose and the displacement (odometry's growing uncertainty)."""
    yaw = float(np.asarray(pose, np.float64)[2])
    dx, dy = float(delta[0]), float(delta[1])
    c, s = np.cos(yaw), np.sin(yaw)
    wrt_pose = np.array([[1.0, 0.0, -s * dx - c * dy], [0.0, 1.0, c * dx - s * dy], [0.0, 0.0, 1.0]])
    wrt_delta = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    return wrt_pose @ np.asarray(pose_covariance) @ wrt_pose.T + wrt_delta @ np.asarray(delta_covariance) @ wrt_delta.T
