"""Depth image -> coarse-to-fine levels of points and normals, in the planar alignment's frame.

The alignment works in the *level frame* of a camera: the camera's centre, axes of base_link
(x forward, y left, z up). A camera mounted level, looking along base x, maps an optical
point ``(X, Y, Z)`` (x right, y down, z forward) to ``(Z, -X, -Y)``; the mount's height
cancels out of planar motion, so it is never needed.

Each level averages the valid depths of ``stride`` x ``stride`` blocks of the input image.
A block whose depths spread more than ``edge_jump`` times its mean straddles a depth edge:
it is left invalid rather than averaged into a surface that is not there. Normals come from
cross products of the level's neighbouring points (central differences), oriented towards
the camera; a pixel next to an invalid or a discontinuous neighbour has none. The per-pixel
work is compiled (``kernels``: block statistics, level depth, points / normals / planes).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..types import Intrinsics, millimetres_to_metres
from . import kernels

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


def depth_metres(depth: np.ndarray) -> np.ndarray:
    """A depth image as float32 metres, NaN invalid (uint16 input is millimetres, 0 invalid)."""
    d = np.asarray(depth)
    if d.ndim != 2:
        raise ValueError(f"expected a depth image (H, W), got shape {d.shape}")
    return millimetres_to_metres(d) if d.dtype == np.uint16 else d.astype(np.float32, copy=False)


def build_pyramid(depth: np.ndarray, intrinsics: Intrinsics, *, strides=(8, 4, 2), depth_min: float = 0.1,
                  depth_max: float = 10.0, edge_jump: float = 0.05, normal_radius: int = 1,
                  max_points: int = 1500) -> Pyramid:
    """The levels of ``depth`` (float metres, NaN invalid, or uint16 mm) at ``strides``, each
    with its valid points thinned to ``max_points``.

    ``intrinsics`` must describe ``depth``'s own resolution.
    """
    d = depth_metres(depth)
    if (intrinsics.width, intrinsics.height) != (d.shape[1], d.shape[0]):
        raise ValueError(f"intrinsics are for {intrinsics.width}x{intrinsics.height}, depth is "
                         f"{d.shape[1]}x{d.shape[0]}")
    d = np.ascontiguousarray(d)
    levels, stats, done = [], None, 1
    for s in sorted({int(s) for s in strides}):  # fine to coarse, each level from the previous one
        if stats is not None and s % done == 0:
            stats = kernels.reduce_blocks(*stats, s // done)
        else:
            stats = kernels.block_stats(d, float(depth_min), float(depth_max), s)
        done = s
        z = kernels.level_depth(*stats, s, float(edge_jump))
        fx, fy = intrinsics.fx / s, intrinsics.fy / s
        # Block (i, j) is centred on input pixel s * j + (s - 1) / 2.
        cx, cy = (intrinsics.cx - (s - 1) / 2.0) / s, (intrinsics.cy - (s - 1) / 2.0) / s
        points, normals, planes = kernels.level_geometry(z, fx, fy, cx, cy, float(edge_jump), int(normal_radius))
        levels.append(Level(s, fx, fy, cx, cy, z, points, normals, planes, _thinned(points, max_points),
                            int(max_points)))
    return Pyramid(tuple(reversed(levels)), width=d.shape[1], height=d.shape[0])
