"""Photometric refinement: the colour images settle the translation the depth leaves loose.

Depth alone pins the rotation (a wall's normal turns with the camera) but barely sees a
translation along a wall or down a corridor, and a Gauss-Newton solution slides there by
centimetres while its residuals stay small: on the turns of the shipped bags, where the
robot slipped 4-8 cm sideways, the alignment came out 3-6 cm off, verified. Textured
surfaces do see it: shifted sideways by ``t``, a wall at depth ``Z`` moves in the image by
``f t / Z``. After the geometric alignment, frame k's points (every ``stride``-th pixel with
a depth, their grey levels blurred by ``blur`` px) are warped into frame k-1 by candidate
poses that differ in one translation component at a time (the lateral, then the forward,
then the lateral again, within ``search`` metres, ``step`` apart; the rotation and tilt kept),
and the pose whose mean truncated grey-level difference is lowest is kept when it is at
least ``margin`` (relative) below the alignment's own, and lower on the points seen from both
poses by ``significance`` standard errors of the mean of their differences. The second test
stops a move that the first rewards only for keeping more points in view (a point out of view
costs the full truncation, a wrong match on a blank wall only the noise): on grey walls with
sensor noise, 12 of 20 millimetre-accurate alignments had moved by 5 to 19 cm.

With it (paper loss, x 1e-3, `cvo eval`): on every pair of the shipped bags the hybrid estimate
went from 0.080 to 0.017 (their test split 0.059 to 0.014); on a simulated hand-held data set
(1776 pairs, the camera wobbling) from 0.019 to 0.006, against 0.348 for zero motion.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..types import Intrinsics
from . import kernels


# ``stride`` and ``blur`` are in pixels of an image this wide and scale with the width: at half
# the size, the same stride left a quarter of the points, and a wobbling hand-held stream at
# 170 x 96 came out worse refined than not (0.19e-3 against 0.067e-3; scaled, 0.050e-3).
REFERENCE_WIDTH = 341
# Points seen from both poses that a move needs at least, for their mean difference to mean
# anything. Their share of frame k's points is no test: a turn or a step forward takes half of
# them out of view, and the shipped bags' right moves (6 to 26 standard errors) kept 45 %.
MIN_SUPPORT = 30


@dataclass(frozen=True)
class PhotoOptions:
    """The refinement's knobs; ``enabled`` False turns it off."""

    enabled: bool = True
    stride: int = 6              # every stride-th pixel of frame k (both ways) with a depth, at REFERENCE_WIDTH
    blur: float = 2.0            # Gaussian sigma (px at REFERENCE_WIDTH) on the grey levels: sensor noise, JPEG
    search: float = 0.1          # half-width (m) of each 1-D search
    step: float = 0.005          # spacing (m) of its candidates
    truncation: float = 10.0     # grey levels: a difference counts at most this much (occlusions)
    margin: float = 0.05         # relative: the refinement moves the estimate only for a clearly lower cost
    significance: float = 3.0    # ... and lower on the points both poses see, by this many standard errors
    depth_min: float = 0.1
    depth_max: float = 10.0

    def __post_init__(self):
        if int(self.stride) < 1 or self.blur < 0 or self.search < 0 or self.step <= 0 or self.truncation <= 0:
            raise ValueError(f"photometric options out of range: {self}")


@dataclass(frozen=True, eq=False)
class PhotoFrame:
    """One frame as the refinement reads it: ``gray`` float32 (H, W) blurred grey levels (the
    frame as the target), ``points`` float32 (N, 3) in the level frame and ``intensity``
    float32 (N,) their grey levels (the frame as the source), ``intrinsics`` of the image."""

    gray: np.ndarray
    points: np.ndarray
    intensity: np.ndarray
    intrinsics: Intrinsics


def photo_frame(rgb: np.ndarray, depth: np.ndarray, intrinsics: Intrinsics,
                options: PhotoOptions = PhotoOptions()) -> PhotoFrame:
    """A frame's ``PhotoFrame``: ``rgb`` uint8 (H, W, 3), ``depth`` float metres (NaN invalid)
    or uint16 millimetres (0 invalid), both at ``intrinsics``' resolution."""
    import cv2

    from .pyramid import depth_metres

    z_full = depth_metres(depth)
    if rgb.shape[:2] != z_full.shape or (intrinsics.width, intrinsics.height) != (z_full.shape[1], z_full.shape[0]):
        raise ValueError(f"colour {rgb.shape[:2]}, depth {z_full.shape} and intrinsics "
                         f"{intrinsics.width}x{intrinsics.height} disagree")
    scale = intrinsics.width / REFERENCE_WIDTH
    gray = cv2.cvtColor(np.ascontiguousarray(rgb), cv2.COLOR_RGB2GRAY).astype(np.float32)  # 10x a numpy mean
    if options.blur > 0:
        gray = cv2.GaussianBlur(gray, (0, 0), float(options.blur) * scale)
    s = max(int(round(options.stride * scale)), 1)
    v, u = np.mgrid[s // 2:z_full.shape[0]:s, s // 2:z_full.shape[1]:s]
    z = z_full[v, u]
    ok = np.isfinite(z) & (z >= options.depth_min) & (z <= options.depth_max)
    u, v, z = u[ok], v[ok], z[ok]
    # Optical (x right, y down, z forward) -> level frame (x forward, y left, z up).
    points = np.stack([z, -(u - intrinsics.cx) / intrinsics.fx * z, -(v - intrinsics.cy) / intrinsics.fy * z], axis=1)
    return PhotoFrame(np.ascontiguousarray(gray, np.float32), np.ascontiguousarray(points, np.float32),
                      np.ascontiguousarray(gray[v, u], np.float32), intrinsics)


def photometric_costs(prev: PhotoFrame, curr: PhotoFrame, candidates, options: PhotoOptions = PhotoOptions()):
    """Mean truncated grey-level difference (K,) of frame k warped into frame k-1 by each
    candidate pose (K, 6) ``(dx, dy, dyaw, dz, roll, pitch)`` (or displacement (K, 3))."""
    c = np.asarray(candidates, np.float64)
    c = c.reshape(-1, c.shape[-1]) if c.ndim > 1 else c.reshape(1, -1)
    if c.shape[1] == 3:
        c = np.concatenate([c, np.zeros((len(c), 3))], axis=1)
    zero = np.zeros(1)
    return np.array([_line(prev, curr, pose, 0, zero, options)[0] for pose in c])


def _line(prev: PhotoFrame, curr: PhotoFrame, pose: np.ndarray, axis: int, offsets: np.ndarray,
          options: PhotoOptions) -> np.ndarray:
    k = prev.intrinsics
    return kernels.photometric_line_cost(prev.gray, k.fx, k.fy, k.cx, k.cy, curr.points, curr.intensity,
                                         np.ascontiguousarray(pose, np.float64), axis, offsets,
                                         float(options.depth_min), float(options.truncation))


def refine_translation(prev: PhotoFrame, curr: PhotoFrame, pose, options: PhotoOptions = PhotoOptions()):
    """``pose`` (6,) refined in its translation by the colour images -> (pose (6,), moved): 1-D
    searches over the lateral, the forward and the lateral component again; the result replaces
    ``pose`` only when its cost is ``margin`` below the cost at ``pose``."""
    start = np.asarray(pose, np.float64).reshape(6)
    if not options.enabled or len(curr.points) == 0:
        return start, False
    offsets = np.arange(-options.search, options.search + options.step / 2, options.step)
    x = start.copy()
    for axis in (1, 0, 1):
        best = int(np.argmin(_line(prev, curr, x, axis, offsets, options)))
        x = x.copy()
        x[axis] += offsets[best]
    before, after = photometric_costs(prev, curr, np.stack([start, x]), options)
    if after < (1.0 - options.margin) * before and _supported(prev, curr, start, x, options):
        return x, True
    return start, False


def _supported(prev: PhotoFrame, curr: PhotoFrame, start: np.ndarray, moved: np.ndarray,
               options: PhotoOptions) -> bool:
    """Whether the points seen from both poses match better at ``moved`` than at ``start``:
    their paired differences' mean ``significance`` standard errors above 0."""
    k = prev.intrinsics
    costs = [kernels.photometric_point_costs(prev.gray, k.fx, k.fy, k.cx, k.cy, curr.points, curr.intensity,
                                             np.ascontiguousarray(pose, np.float64), float(options.depth_min),
                                             float(options.truncation)) for pose in (start, moved)]
    gain = (costs[0] - costs[1])[np.isfinite(costs[0]) & np.isfinite(costs[1])]
    if len(gain) < MIN_SUPPORT:
        return False
    spread = float(gain.std(ddof=1))
    return float(gain.mean()) > options.significance * spread / np.sqrt(len(gain))


def warm_up() -> None:
    """Load the refinement's compiled kernel now (from its on-disk cache), not at a stream's first pair."""
    intrinsics = Intrinsics.from_hfov(32, 24, 70.0)
    rng = np.random.default_rng(0)
    frame = photo_frame(rng.integers(0, 255, (24, 32, 3), dtype=np.uint8), np.full((24, 32), 2.0, np.float32),
                        intrinsics, PhotoOptions(stride=1, blur=0.0))
    refine_translation(frame, frame, np.zeros(6))
