"""The alignment's inner loops, compiled (numba): projective association, point-to-plane
linearisation, a level's Gauss-Newton iterations, the truncated cost of candidate starts, the colour images' cost along a line
of candidate translations, and the pyramid's levels.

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

A hand-held camera's alignment (``planar``'s ``free_tilt``) also frees the relative height,
roll and pitch: ``p = Rz(yaw) Ry(pitch) Rx(roll) q + (dx, dy, dz)``, a pose ``(dx, dy, yaw, dz,
roll, pitch)``, in kernels of their own (``*_tilted``): folded into the planar ones, the
general rotation and the branches slowed the VO node's planar path by 8 %, and an inlined
helper for the per-point truncated term, shared by both, slowed both truncated costs by 25 %.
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
    # numba's float() keeps a float32 a float32: the height is widened, or n_z * p_z, the one
    # product without a float64 factor, rounds to float32 (1e-7 of the residual's terms).
    qx, qy = points[n, 0], points[n, 1]
    return qx, c * qx - s * qy + dx, s * qx + c * qy + dy, np.float64(points[n, 2])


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


# -- with the tilt free ------------------------------------------------------------------------


@njit(cache=True, nogil=True, inline="always")
def _rotation(yaw, roll, pitch):
    """``Rz(yaw) Ry(pitch) Rx(roll)`` (3, 3)."""
    c, s = math.cos(yaw), math.sin(yaw)
    cr, sr = math.cos(roll), math.sin(roll)
    cp, sp = math.cos(pitch), math.sin(pitch)
    r = np.empty((3, 3))
    r[0, 0], r[0, 1], r[0, 2] = c * cp, c * sp * sr - s * cr, c * sp * cr + s * sr
    r[1, 0], r[1, 1], r[1, 2] = s * cp, s * sp * sr + c * cr, s * sp * cr - c * sr
    r[2, 0], r[2, 1], r[2, 2] = -sp, cp * sr, cp * cr
    return r


@njit(cache=True, nogil=True, inline="always")
def _moved_tilted(points, n, r, dx, dy, dz):
    """Source point ``n``'s forward coordinate, and the point moved by rotation ``r`` and ``(dx, dy, dz)``."""
    qx, qy, qz = points[n, 0], points[n, 1], points[n, 2]
    return (qx, r[0, 0] * qx + r[0, 1] * qy + r[0, 2] * qz + dx, r[1, 0] * qx + r[1, 1] * qy + r[1, 2] * qz + dy,
            r[2, 0] * qx + r[2, 1] * qy + r[2, 2] * qz + dz)


@njit(cache=True, nogil=True)
def linearise_tilted(planes, h, w, fx, fy, cx, cy, points, pose, depth_diff_max, depth_min, noise_a, noise_b,
                     huber_delta, inlier_sigma):
    """``linearise`` in the six unknowns of ``pose`` ``(dx, dy, yaw, dz, roll, pitch)``:
    (hessian (6, 6), gradient (6,), chi2, count, inliers)."""
    dx, dy, yaw, dz, roll, pitch = pose[0], pose[1], pose[2], pose[3], pose[4], pose[5]
    rot = _rotation(yaw, roll, pitch)
    c, s = math.cos(yaw), math.sin(yaw)
    cr, sr = math.cos(roll), math.sin(roll)
    cp, sp = math.cos(pitch), math.sin(pitch)
    hess = np.zeros((6, 6))
    grad = np.zeros(6)
    jac = np.zeros(6)
    chi2 = 0.0
    count = 0
    inliers = 0
    limit = inlier_sigma * inlier_sigma
    for n in range(points.shape[0]):
        qx, px, py, pz = _moved_tilted(points, n, rot, dx, dy, dz)
        k = _associate(planes, h, w, fx, fy, cx, cy, px, py, pz, depth_diff_max, depth_min)
        if k < 0:
            continue
        nx, ny, nz = planes[k, 0], planes[k, 1], planes[k, 2]
        r = nx * px + ny * py + nz * pz + planes[k, 3]
        s2 = _variance(qx, planes[k, 4], noise_a, noise_b)
        ar = abs(r)
        wt = (1.0 if ar <= huber_delta else huber_delta / ar) / s2
        # The translation's, the yaw's (e_z x (p - t)), and the tilt's: Rz Ry (e_x x Rx q) for
        # roll, Rz (e_y x Ry Rx q) for pitch.
        qy, qz = points[n, 1], points[n, 2]
        my, mz = cr * qy - sr * qz, sr * qy + cr * qz       # Rx q (its x is qx)
        ax, ay, az = sp * my, -mz, cp * my                   # Ry (e_x x Rx q)
        bx, bz = -sp * qx + cp * mz, -(cp * qx + sp * mz)   # e_y x (Ry Rx q)
        jac[0], jac[1], jac[2], jac[3] = nx, ny, nx * (dy - py) + ny * (px - dx), nz
        jac[4] = nx * (c * ax - s * ay) + ny * (s * ax + c * ay) + nz * az
        jac[5] = (nx * c + ny * s) * bx + nz * bz
        for a in range(6):
            grad[a] += wt * jac[a] * r
            for b in range(a, 6):
                hess[a, b] += wt * jac[a] * jac[b]
        chi2 += wt * r * r
        count += 1
        if r * r <= limit * s2:
            inliers += 1
    for a in range(6):
        for b in range(a):
            hess[a, b] = hess[b, a]
    return hess, grad, chi2, count, inliers


@njit(cache=True, nogil=True)
def truncated_cost_tilted(planes, h, w, fx, fy, cx, cy, points, candidates, depth_diff_max, depth_min, noise_a,
                          noise_b):
    """``truncated_cost`` of candidate poses (K, 6) ``(dx, dy, yaw, dz, roll, pitch)``."""
    out = np.zeros(candidates.shape[0])
    if points.shape[0] == 0:
        return out
    for m in range(candidates.shape[0]):
        rot = _rotation(candidates[m, 2], candidates[m, 4], candidates[m, 5])
        dx, dy, dz = candidates[m, 0], candidates[m, 1], candidates[m, 3]
        total = 0.0
        for n in range(points.shape[0]):
            qx, px, py, pz = _moved_tilted(points, n, rot, dx, dy, dz)
            k = _associate(planes, h, w, fx, fy, cx, cy, px, py, pz, depth_diff_max, depth_min)
            if k < 0:
                total += 9.0
                continue
            r = planes[k, 0] * px + planes[k, 1] * py + planes[k, 2] * pz + planes[k, 3]
            total += min(r * r / _variance(qx, planes[k, 4], noise_a, noise_b), 9.0)
        out[m] = total / points.shape[0]
    return out


# -- Gauss-Newton ------------------------------------------------------------------------------
# One level's iterations as one call: in Python, each step's bookkeeping around the
# linearisation (scaling, the priors, the solve, the clamp) cost more than the linearisation.


@njit(cache=True, nogil=True)
def _solve(a, b):
    """``a x = b`` for a small system: LU with partial pivoting; a singular ``a`` (an unobserved
    direction and no prior on it) gets the least-squares solution, a non-finite one NaN."""
    n = b.shape[0]
    if not (np.all(np.isfinite(a)) and np.all(np.isfinite(b))):
        return np.full(n, np.nan)
    m, y = a.copy(), b.copy()
    for k in range(n):
        p, big = k, abs(m[k, k])
        for i in range(k + 1, n):
            if abs(m[i, k]) > big:
                p, big = i, abs(m[i, k])
        if big == 0.0:
            return np.linalg.lstsq(a, b, rcond=n * 2.220446049250313e-16)[0]
        if p != k:
            for j in range(n):
                m[k, j], m[p, j] = m[p, j], m[k, j]
            y[k], y[p] = y[p], y[k]
        for i in range(k + 1, n):
            f = m[i, k] / m[k, k]
            for j in range(k + 1, n):
                m[i, j] -= f * m[k, j]
            y[i] -= f * y[k]
    x = np.empty(n)
    for k in range(n - 1, -1, -1):
        total = y[k]
        for j in range(k + 1, n):
            total -= m[k, j] * x[j]
        x[k] = total / m[k, k]
    return x


@njit(cache=True, nogil=True)
def posterior(hess, chi2, count, covariance_scale, planar, tilt):
    """The normal equations' information at a linearisation -> (data and both priors, the data
    and the tilt's prior alone, the data's divisor ``kappa sigma^2``), where ``sigma^2`` is the
    residuals' normalised variance, at least 1/4 (one pair cannot prove the model too
    pessimistic); ``tilt`` is zeros for a planar alignment."""
    variance = max(chi2 / max(count - hess.shape[0], 1), 0.25)
    scale = covariance_scale * variance
    data = hess / scale + tilt
    return data + planar, data, scale


@njit(cache=True, nogil=True)
def gauss_newton(planes, h, w, fx, fy, cx, cy, points, x0, iters, depth_diff_max, depth_min, noise_a, noise_b,
                 huber_delta, inlier_sigma, covariance_scale, mean, planar, tilt, max_step, tolerance, step0):
    """At most ``iters`` steps from ``x0`` (3: planar, or 6: with the tilt) -> (x, last step,
    steps). Each solves ``(H / (kappa sigma^2) + tilt + planar) delta = -(g / (kappa sigma^2) +
    (planar + tilt) (x - mean))``, clamped to ``max_step`` per component, direction kept (a
    nearly singular system must not throw the estimate metres away in one step); the level ends when a step is under ``tolerance``, or fewer than 3 points associate. When the
    last two steps point against each other, projective association is flipping between two
    pixel assignments, and the midpoint is returned. ``step0``: the step before this level's."""
    free = x0.shape[0]
    x, step = x0.copy(), step0.copy()
    last = np.full(free, np.nan)
    iterations = 0
    information = planar + tilt
    for _ in range(iters):
        if free == 6:
            hess, grad, chi2, count, _ = linearise_tilted(planes, h, w, fx, fy, cx, cy, points, x, depth_diff_max,
                                                          depth_min, noise_a, noise_b, huber_delta, inlier_sigma)
        else:
            hess, grad, chi2, count, _ = linearise(planes, h, w, fx, fy, cx, cy, points, x[0], x[1], x[2],
                                                   depth_diff_max, depth_min, noise_a, noise_b, huber_delta,
                                                   inlier_sigma)
        if count < 3:
            break
        info, _, scale = posterior(hess, chi2, count, covariance_scale, planar, tilt)
        rhs = np.empty(free)
        for i in range(free):
            prior = 0.0
            for j in range(free):
                prior += information[i, j] * (x[j] - mean[j])
            rhs[i] = -(grad[i] / scale + prior)
        last = step
        step = _solve(info, rhs)
        biggest = np.max(np.abs(step))
        if biggest > max_step:
            step = step * (max_step / biggest)
        x = x + step
        iterations += 1
        if np.max(np.abs(step)) < tolerance:
            break
    if iterations > 0 and np.all(np.isfinite(last)) and np.dot(step, last) < 0.0:
        x, step = x - step / 2, step / 2
    return x, step, iterations


# -- photometric ------------------------------------------------------------------------------


@njit(cache=True, nogil=True, inline="always")
def _bilinear(gray, u, v):
    j, i = int(u), int(v)
    a, b = u - j, v - i
    return ((1.0 - a) * (1.0 - b) * gray[i, j] + a * (1.0 - b) * gray[i, j + 1]
            + (1.0 - a) * b * gray[i + 1, j] + a * b * gray[i + 1, j + 1])


@njit(cache=True, nogil=True)
def photometric_line_cost(gray, fx, fy, cx, cy, points, intensity, pose, axis, offsets, depth_min, truncation):
    """Mean over frame k's points (N, 3, level frame) of ``min(|I_{k-1}(pi(p)) - I_k|,
    truncation)`` for each candidate along a line: ``pose`` (6,) with ``offsets`` (K,) added
    to its component ``axis`` (0 or 1: dx or dy). ``I_{k-1}`` is sampled bilinearly in
    ``gray`` (H, W); a point that leaves the image, or comes closer than ``depth_min``, costs
    ``truncation``. The candidates share the rotation, so each point is rotated once, not once
    per candidate, and sideways candidates (``axis`` 1) share its depth and image row too:
    a refinement takes 1.9 ms against 3.3 looping over whole poses, and the same sums to the bit."""
    h, w = gray.shape
    k = offsets.shape[0]
    out = np.zeros(k)
    if points.shape[0] == 0:
        return out
    r = _rotation(pose[2], pose[4], pose[5])
    t = np.empty((k, 3))
    for m in range(k):
        t[m, 0], t[m, 1], t[m, 2] = pose[0], pose[1], pose[3]
        t[m, axis] = pose[axis] + offsets[m]
    for n in range(points.shape[0]):
        qx, qy, qz = points[n, 0], points[n, 1], points[n, 2]
        bx = r[0, 0] * qx + r[0, 1] * qy + r[0, 2] * qz
        by = r[1, 0] * qx + r[1, 1] * qy + r[1, 2] * qz
        bz = r[2, 0] * qx + r[2, 1] * qy + r[2, 2] * qz
        target = intensity[n]
        if axis == 1:
            px, pz = bx + t[0, 0], bz + t[0, 2]
            v = cy - fy * pz / px
            if not (px > depth_min and 0.0 <= v < h - 1):
                for m in range(k):
                    out[m] += truncation
                continue
            for m in range(k):
                u = cx - fx * (by + t[m, 1]) / px
                if not 0.0 <= u < w - 1:
                    out[m] += truncation
                    continue
                out[m] += min(abs(_bilinear(gray, u, v) - target), truncation)
            continue
        for m in range(k):
            px, py, pz = bx + t[m, 0], by + t[m, 1], bz + t[m, 2]
            if not px > depth_min:
                out[m] += truncation
                continue
            u = cx - fx * py / px
            v = cy - fy * pz / px
            if not (0.0 <= u < w - 1 and 0.0 <= v < h - 1):
                out[m] += truncation
                continue
            out[m] += min(abs(_bilinear(gray, u, v) - target), truncation)
    return out / points.shape[0]


@njit(cache=True, nogil=True)
def photometric_point_costs(gray, fx, fy, cx, cy, points, intensity, pose, depth_min, truncation):
    """Per point of frame k, ``min(|I_{k-1}(pi(p)) - I_k|, truncation)`` at ``pose`` (6,), NaN
    for a point that leaves the image or comes closer than ``depth_min`` (N,)."""
    h, w = gray.shape
    out = np.full(points.shape[0], np.nan)
    r = _rotation(pose[2], pose[4], pose[5])
    for n in range(points.shape[0]):
        qx, qy, qz = points[n, 0], points[n, 1], points[n, 2]
        px = r[0, 0] * qx + r[0, 1] * qy + r[0, 2] * qz + pose[0]
        py = r[1, 0] * qx + r[1, 1] * qy + r[1, 2] * qz + pose[1]
        pz = r[2, 0] * qx + r[2, 1] * qy + r[2, 2] * qz + pose[3]
        if not px > depth_min:
            continue
        u = cx - fx * py / px
        v = cy - fy * pz / px
        if 0.0 <= u < w - 1 and 0.0 <= v < h - 1:
            out[n] = min(abs(_bilinear(gray, u, v) - intensity[n]), truncation)
    return out


# -- pyramid levels ------------------------------------------------------------------------------
# float32 throughout, each constant rounded to float32 first and each sum taken in the order
# of the whole-array numpy code these loops replaced, so that the levels (and every figure made
# from them) stayed the same to the bit; one pass per level instead of ~40 temporaries (1.7 ->
# 0.9 ms a frame at 341 x 192). ``nogil``: the VO node's executor runs meanwhile.


@njit(cache=True, nogil=True)
def block_stats(depth, depth_min, depth_max, factor):
    """A depth image (float32 metres, NaN invalid) -> (sum, count, min, max) of its ``factor``
    x ``factor`` blocks, float32: depths outside ``[depth_min, depth_max]`` are invalid; sums
    and counts add in row-major order of the block, min / max skip invalid depths (NaN where a
    block has none)."""
    h, w = depth.shape[0] // factor, depth.shape[1] // factor
    lo_ok, hi_ok = np.float32(depth_min), np.float32(depth_max)
    t = np.zeros((h, w), np.float32)
    c = np.zeros((h, w), np.float32)
    lo = np.full((h, w), np.float32(np.inf), np.float32)
    hi = np.full((h, w), np.float32(-np.inf), np.float32)
    # Streaming over the input rows adds each block's pixels in its row-major order.
    for r in range(h * factor):
        i = r // factor
        for q in range(w * factor):
            d = depth[r, q]
            if d >= lo_ok and d <= hi_ok:
                j = q // factor
                t[i, j] += d
                c[i, j] += np.float32(1.0)
                lo[i, j] = min(lo[i, j], d)
                hi[i, j] = max(hi[i, j], d)
    for i in range(h):
        for j in range(w):
            if c[i, j] == 0:
                lo[i, j] = hi[i, j] = np.float32(np.nan)
    return t, c, lo, hi


@njit(cache=True, nogil=True)
def reduce_blocks(total, count, low, high, factor):
    """Block statistics of ``factor`` x ``factor`` blocks: sums and counts added in row-major
    order of the block, min / max skipping NaN (a block with no valid depth stays NaN)."""
    h, w = total.shape[0] // factor, total.shape[1] // factor
    t = np.empty((h, w), np.float32)
    c = np.empty((h, w), np.float32)
    lo = np.empty((h, w), np.float32)
    hi = np.empty((h, w), np.float32)
    for i in range(h):
        for j in range(w):
            i0, j0 = i * factor, j * factor
            st, sc, sl, sh = total[i0, j0], count[i0, j0], low[i0, j0], high[i0, j0]
            for di in range(factor):
                for dj in range(factor):
                    if di or dj:
                        st += total[i0 + di, j0 + dj]
                        sc += count[i0 + di, j0 + dj]
                        v = low[i0 + di, j0 + dj]
                        if sl != sl or v < sl:
                            sl = v
                        v = high[i0 + di, j0 + dj]
                        if sh != sh or v > sh:
                            sh = v
            t[i, j], c[i, j], lo[i, j], hi[i, j] = st, sc, sl, sh
    return t, c, lo, hi


@njit(cache=True, nogil=True)
def level_depth(total, count, low, high, stride, edge_jump):
    """Mean depth of each block, NaN where under half its pixels are valid or its depths spread
    more than ``edge_jump`` times the mean (a depth edge)."""
    h, w = total.shape
    z = np.empty((h, w), np.float32)
    jump = np.float32(edge_jump)
    need = stride * stride
    for i in range(h):
        for j in range(w):
            c = count[i, j]
            m = total[i, j] / (c if c > np.float32(1.0) else np.float32(1.0))
            if c * np.float32(2.0) >= need and high[i, j] - low[i, j] <= jump * m:
                z[i, j] = m
            else:
                z[i, j] = np.float32(np.nan)
    return z


@njit(cache=True, nogil=True)
def level_geometry(z, fx, fy, cx, cy, edge_jump, radius):
    """A level's depth (h, w) -> points (h, w, 3) in the level frame, normals (h, w, 3) from
    central differences ``radius`` pixels wide (towards the camera; NaN at the border, across
    a depth edge or without depth) and plane rows (h * w, 5) ``(n, -n . p, depth)``."""
    h, w = z.shape
    fcx, fcy, ffx, ffy = np.float32(cx), np.float32(cy), np.float32(fx), np.float32(fy)
    points = np.empty((h, w, 3), np.float32)
    for i in range(h):
        v = (np.float32(i) - fcy) / ffy
        for j in range(w):
            u = (np.float32(j) - fcx) / ffx
            d = z[i, j]
            points[i, j, 0], points[i, j, 1], points[i, j, 2] = d, -u * d, -v * d
    normals = np.full((h, w, 3), np.float32(np.nan), np.float32)
    k = radius
    reach_scale = np.float32(4.0 * k * edge_jump)
    for i in range(k, h - k):
        for j in range(k, w - k):
            x, y, zz = points[i, j, 0], points[i, j, 1], points[i, j, 2]
            ux = points[i, j + k, 0] - points[i, j - k, 0]
            uy = points[i, j + k, 1] - points[i, j - k, 1]
            uz = points[i, j + k, 2] - points[i, j - k, 2]
            vx = points[i + k, j, 0] - points[i - k, j, 0]
            vy = points[i + k, j, 1] - points[i - k, j, 1]
            vz = points[i + k, j, 2] - points[i - k, j, 2]
            ncx, ncy, ncz = uy * vz - uz * vy, uz * vx - ux * vz, ux * vy - uy * vx
            norm = np.float32(math.sqrt(np.float64(ncx * ncx + ncy * ncy + ncz * ncz)))
            r = reach_scale * x
            reach = r * r
            if ux * ux + uy * uy + uz * uz < reach and vx * vx + vy * vy + vz * vz < reach and norm > 0:
                sign = -1.0 if ncx * x + ncy * y + ncz * zz > 0 else 1.0
                scale = np.float32(sign / np.float64(norm))
                normals[i, j, 0], normals[i, j, 1], normals[i, j, 2] = ncx * scale, ncy * scale, ncz * scale
    planes = np.empty((h * w, 5), np.float32)
    for i in range(h):
        for j in range(w):
            row = i * w + j
            n0, n1, n2 = normals[i, j, 0], normals[i, j, 1], normals[i, j, 2]
            planes[row, 0], planes[row, 1], planes[row, 2] = n0, n1, n2
            planes[row, 3] = -(n0 * points[i, j, 0] + n1 * points[i, j, 1] + n2 * points[i, j, 2])
            planes[row, 4] = z[i, j]
    return points, normals, planes
