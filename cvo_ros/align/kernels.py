"""The alignment's inner loops, compiled (numba): projective association, point-to-plane
linearisation and the truncated cost of candidate starts.

Each loop visits a level's source points once and accumulates what the Gauss-Newton step
needs, so one linearisation of ~1500 points costs tens of microseconds where the same work
as whole-array numpy expressions cost ~0.4 ms (about 30 temporaries of a few kB each: the
per-call overhead, not the arithmetic, dominated). Compiled code is cached on disk beside
this module (``cache=True``), so only the first process after an install pays the
compilation (a few seconds); ``nogil`` lets the VO node's other threads run meanwhile.

The model (see ``planar``): a source point ``q`` (level frame of frame k) moves to
``p = R(yaw) q + (dx, dy, 0)``; it projects into the target (frame k-1) at pixel
``(i, j) = rint(fy * (-p_z / p_x) + cy, fx * (-p_y / p_x) + cx)``, whose plane row
``(n_x, n_y, n_z, -n . p_t, depth)`` gives the residual ``r = n . p + row[3]``. An
association needs ``p_x > depth_min``, the pixel inside the image, a normal there, and
``|p_x - depth| <= depth_diff_max``.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True, nogil=True, inline="always")
def _associate(planes, h, w, fx, fy, cx, cy, px, py, pz, depth_diff_max, depth_min):
    """The target's plane row index for a moved point, -1 when it has no usable association."""
    if not px > depth_min:
        return -1
    j = np.rint(fx * (-py) / px + cx)
    i = np.rint(fy * (-pz) / px + cy)
    if not (0.0 <= j < w and 0.0 <= i < h):
        return -1
    k = int(i) * w + int(j)
    # NaN normal or depth fails the comparisons too.
    if not (planes[k, 0] == planes[k, 0] and abs(px - planes[k, 4]) <= depth_diff_max):
        return -1
    return k


@njit(cache=True, nogil=True, inline="always")
def _moved(points, n, c, s, dx, dy):
    """Source point ``n``'s forward coordinate, and the point moved by ``(dx, dy)`` and the rotation ``(c, s)``."""
    qx, qy = float(points[n, 0]), float(points[n, 1])
    return qx, c * qx - s * qy + dx, s * qx + c * qy + dy, float(points[n, 2])


@njit(cache=True, nogil=True, inline="always")
def _variance(z_source, z_target, noise_a, noise_b):
    """``s^2``: the depth-noise variances of both ends of an association."""
    ss = noise_a + noise_b * z_source * z_source
    st = noise_a + noise_b * z_target * z_target
    return ss * ss + st * st


@njit(cache=True, nogil=True)
def linearise(planes, h, w, fx, fy, cx, cy, points, dx, dy, yaw, depth_diff_max, depth_min, noise_a, noise_b,
              huber_delta, inlier_sigma):
    """Point-to-plane normal equations at ``(dx, dy, yaw)``: (hessian (3, 3), gradient (3,),
    chi2, count, inliers), each residual weighted by ``huber / s^2`` with the depth-noise
    model ``s(z) = a + b z^2`` of both ends; an inlier has ``|r| <= inlier_sigma * s``."""
    c, s = math.cos(yaw), math.sin(yaw)
    hess = np.zeros((3, 3))
    grad = np.zeros(3)
    chi2 = 0.0
    count = 0
    inliers = 0
    limit = inlier_sigma * inlier_sigma
    for n in range(points.shape[0]):
        qx, px, py, pz = _moved(points, n, c, s, dx, dy)
        k = _associate(planes, h, w, fx, fy, cx, cy, px, py, pz, depth_diff_max, depth_min)
        if k < 0:
            continue
        nx, ny = planes[k, 0], planes[k, 1]
        r = nx * px + ny * py + planes[k, 2] * pz + planes[k, 3]
        s2 = _variance(qx, planes[k, 4], noise_a, noise_b)
        ar = abs(r)
        wt = (1.0 if ar <= huber_delta else huber_delta / ar) / s2
        j0, j1, j2 = nx, ny, nx * (dy - py) + ny * (px - dx)
        hess[0, 0] += wt * j0 * j0
        hess[0, 1] += wt * j0 * j1
        hess[0, 2] += wt * j0 * j2
        hess[1, 1] += wt * j1 * j1
        hess[1, 2] += wt * j1 * j2
        hess[2, 2] += wt * j2 * j2
        grad[0] += wt * j0 * r
        grad[1] += wt * j1 * r
        grad[2] += wt * j2 * r
        chi2 += wt * r * r
        count += 1
        if r * r <= limit * s2:
            inliers += 1
    hess[1, 0], hess[2, 0], hess[2, 1] = hess[0, 1], hess[0, 2], hess[1, 2]
    return hess, grad, chi2, count, inliers


@njit(cache=True, nogil=True)
def truncated_cost(planes, h, w, fx, fy, cx, cy, points, candidates, depth_diff_max, depth_min, noise_a, noise_b):
    """Mean over the points of ``min((r / s)^2, 9)`` (9 without an association) per candidate (K, 3)."""
    out = np.zeros(candidates.shape[0])
    if points.shape[0] == 0:
        return out
    for m in range(candidates.shape[0]):
        dx, dy, yaw = candidates[m, 0], candidates[m, 1], candidates[m, 2]
        c, s = math.cos(yaw), math.sin(yaw)
        total = 0.0
        for n in range(points.shape[0]):
            qx, px, py, pz = _moved(points, n, c, s, dx, dy)
            k = _associate(planes, h, w, fx, fy, cx, cy, px, py, pz, depth_diff_max, depth_min)
            if k < 0:
                total += 9.0
                continue
            r = planes[k, 0] * px + planes[k, 1] * py + planes[k, 2] * pz + planes[k, 3]
            total += min(r * r / _variance(qx, planes[k, 4], noise_a, noise_b), 9.0)
        out[m] = total / points.shape[0]
    return out
