"""Depth image -> coarse-to-fine levels of points and normals, in the planar alignment's frame.

The alignment works in the *level frame* of a camera: the camera's centre, axes of base_link
(x forward, y left, z up). A camera mounted level, looking along base x, maps an optical
point ``(X, Y, Z)`` (x right, y down, z forward) to ``(Z, -X, -Y)``; the mount's height
cancels out of planar motion, so it is never needed.

Each level averages the valid depths of ``stride`` x ``stride`` blocks of the input image.
A block whose depths spread more than ``edge_jump`` times its mean straddles a depth edge:
it is left invalid rather than averaged into a surface that is not there. Normals come from
cross products of the level's neighbouring points (central differences), oriented towards
the camera; a pixel next to an invalid or a discontinuous neighbour has none.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..types import Intrinsics, millimetres_to_metres

# Optical (x right, y down, z forward) -> level frame (x forward, y left, z up).
LEVEL_FROM_OPTICAL = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])


@dataclass(frozen=True, eq=False)
class Level:
    """One pyramid level of one frame.

    ``points`` float32 (h, w, 3) in the level frame, NaN where the depth is invalid;
    ``normals`` float32 (h, w, 3), NaN where unknown; ``depth`` float32 (h, w) metres (NaN
    invalid); ``fx, fy, cx, cy`` the level's pinhole intrinsics (pixel centres at integers);
    ``planes`` float32 (h * w, 5): per pixel ``(n_x, n_y, n_z, -n . p, depth)``, what an
    association reads, gathered in one step (NaN where there is no normal); ``sources``
    float32 (N, 3): the valid points thinned to at most ``max_points``, what this frame
    contributes when it is the one aligned (made with the level, off an alignment's path).
    """

    stride: int
    fx: float
    fy: float
    cx: float
    cy: float
    depth: np.ndarray
    points: np.ndarray
    normals: np.ndarray
    planes: np.ndarray
    sources: np.ndarray
    max_points: int

    @property
    def shape(self) -> tuple[int, int]:
        return self.depth.shape

    def valid_points(self, max_points: int) -> np.ndarray:
        """The level's valid points (N, 3), thinned to at most ``max_points`` by a regular step."""
        return self.sources if max_points == self.max_points else _thinned(self.points, max_points)


def _thinned(points: np.ndarray, max_points: int) -> np.ndarray:
    pts = points.reshape(-1, 3)
    idx = np.flatnonzero(np.isfinite(pts[:, 0]))
    if len(idx) > max_points:
        idx = idx[np.linspace(0, len(idx) - 1, max_points).astype(np.int64)]
    return pts[idx]


@dataclass(frozen=True, eq=False)
class Pyramid:
    """The levels of one frame, coarse to fine (strides as given, largest first)."""

    levels: tuple[Level, ...]
    width: int
    height: int

    def level(self, stride: int) -> Level:
        for lv in self.levels:
            if lv.stride == stride:
                return lv
        raise KeyError(f"no pyramid level of stride {stride} (have {[lv.stride for lv in self.levels]})")


def depth_metres(depth: np.ndarray, *, depth_min: float, depth_max: float) -> np.ndarray:
    """float32 metres with NaN outside ``[depth_min, depth_max]`` (uint16 input is millimetres, 0 invalid)."""
    d = np.asarray(depth)
    if d.ndim != 2:
        raise ValueError(f"expected a depth image (H, W), got shape {d.shape}")
    d = millimetres_to_metres(d) if d.dtype == np.uint16 else d.astype(np.float32, copy=True)
    with np.errstate(invalid="ignore"):
        d[~((d >= depth_min) & (d <= depth_max))] = np.nan
    return d


def _reduce(stats, factor: int):
    """Block statistics (sum, count, min, max) of ``factor`` x ``factor`` blocks of finer ones.

    Min and max skip NaN (``fmin`` / ``fmax``): a block with no valid depth stays NaN."""
    total, count, lo, hi = stats
    h, w = total.shape[0] // factor, total.shape[1] // factor

    def part(a, di, dj):
        return a[di: h * factor: factor, dj: w * factor: factor]

    out = [part(a, 0, 0).copy() for a in stats]
    for di in range(factor):  # strided views: much faster than reducing a reshaped copy
        for dj in range(factor):
            if di or dj:
                out[0] += part(total, di, dj)
                out[1] += part(count, di, dj)
                np.fmin(out[2], part(lo, di, dj), out=out[2])
                np.fmax(out[3], part(hi, di, dj), out=out[3])
    return tuple(out)


def _level_depth(stats, stride: int, edge_jump: float) -> np.ndarray:
    total, count, lo, hi = stats
    z = total / np.maximum(count, 1)
    ok = (count * 2 >= stride * stride) & (hi - lo <= edge_jump * z)
    return np.where(ok, z, np.nan).astype(np.float32)


def _normals(x: np.ndarray, y: np.ndarray, z: np.ndarray, edge_jump: float, radius: int = 1) -> np.ndarray:
    """Normals (h, w, 3) from central differences ``radius`` pixels wide, towards the camera."""
    n = np.full(x.shape + (3,), np.nan, np.float32)
    k = int(radius)
    inner = (slice(k, -k), slice(k, -k))

    def du(a):
        return a[k:-k, 2 * k:] - a[k:-k, : -2 * k]

    def dv(a):
        return a[2 * k:, k:-k] - a[: -2 * k, k:-k]

    ux, uy, uz, vx, vy, vz = du(x), du(y), du(z), dv(x), dv(y), dv(z)
    cx, cy, cz = uy * vz - uz * vy, uz * vx - ux * vz, ux * vy - uy * vx
    norm = np.sqrt(cx * cx + cy * cy + cz * cz)
    # Neighbours further apart than a depth edge allows belong to different surfaces.
    reach = (4.0 * k * edge_jump * x[inner]) ** 2
    smooth = (ux * ux + uy * uy + uz * uz < reach) & (vx * vx + vy * vy + vz * vz < reach) & (norm > 0)
    with np.errstate(invalid="ignore", divide="ignore"):
        toward = cx * x[inner] + cy * y[inner] + cz * z[inner] > 0
        scale = np.where(smooth, np.where(toward, -1.0, 1.0) / norm, np.nan).astype(np.float32)
    n[k:-k, k:-k, 0] = cx * scale
    n[k:-k, k:-k, 1] = cy * scale
    n[k:-k, k:-k, 2] = cz * scale
    return n


def build_pyramid(depth: np.ndarray, intrinsics: Intrinsics, *, strides=(8, 4, 2), depth_min: float = 0.1,
                  depth_max: float = 10.0, edge_jump: float = 0.05, normal_radius: int = 1,
                  max_points: int = 1500) -> Pyramid:
    """The levels of ``depth`` (float metres, NaN invalid, or uint16 mm) at ``strides``, each
    with its valid points thinned to ``max_points``.

    ``intrinsics`` must describe ``depth``'s own resolution.
    """
    d = depth_metres(depth, depth_min=depth_min, depth_max=depth_max)
    if (intrinsics.width, intrinsics.height) != (d.shape[1], d.shape[0]):
        raise ValueError(f"intrinsics are for {intrinsics.width}x{intrinsics.height}, depth is "
                         f"{d.shape[1]}x{d.shape[0]}")
    valid = np.isfinite(d)
    full = (np.where(valid, d, 0.0), valid.astype(np.float32), d, d)   # sum, count, min, max (NaN: none)
    levels, stats, done = [], full, 1
    for s in sorted({int(s) for s in strides}):  # fine to coarse, each level from the previous one
        stats = _reduce(stats, s // done) if s % done == 0 else _reduce(full, s)
        done = s
        z = _level_depth(stats, s, edge_jump)
        h, w = z.shape
        fx, fy = intrinsics.fx / s, intrinsics.fy / s
        # Block (i, j) is centred on input pixel s * j + (s - 1) / 2.
        cx, cy = (intrinsics.cx - (s - 1) / 2.0) / s, (intrinsics.cy - (s - 1) / 2.0) / s
        u = (np.arange(w, dtype=np.float32) - np.float32(cx)) / np.float32(fx)
        v = (np.arange(h, dtype=np.float32) - np.float32(cy)) / np.float32(fy)
        px, py, pz = z, -u[None, :] * z, -v[:, None] * z   # forward = optical z, left = -x, up = -y
        points = np.stack([px, py, pz], axis=-1)
        normals = _normals(px, py, pz, edge_jump, normal_radius)
        planes = np.empty((h, w, 5), np.float32)
        planes[..., :3] = normals
        planes[..., 3] = -(normals[..., 0] * px + normals[..., 1] * py + normals[..., 2] * pz)
        planes[..., 4] = z
        planes = planes.reshape(-1, 5)
        levels.append(Level(s, fx, fy, cx, cy, z, points, normals, planes, _thinned(points, max_points),
                            int(max_points)))
    return Pyramid(tuple(reversed(levels)), width=d.shape[1], height=d.shape[0])
