"""Sensor noise: Gaussian noise on colour, a Redwood-like model on depth.

Colour (Habitat's Gaussian noise model): ``rgb / 255 + N(0, intensity)``, clipped, intensity
0.1. Depth (after Habitat's Redwood model, without its scanned distortion table): every pixel
reads a neighbour jittered by N(0, 0.25 px); depth is turned into disparity ``35.130 / d``,
perturbed by N(0, 0.027778) and quantised to 1/8 disparity units, which gives the error's
growth with the square of the distance; near depth discontinuities pixels drop out (NaN) with
probability ``hole_probability``. Depth is finally clipped to 0.1 .. 10 m.
"""

from __future__ import annotations

import numpy as np

MIN_DEPTH = 0.1
MAX_DEPTH = 10.0
RGB_INTENSITY = 0.1
DISPARITY_BASE = 35.130
DISPARITY_SIGMA = 0.027778
DISPARITY_STEPS = 8.0
JITTER_SIGMA = 0.25
EDGE_JUMP = 0.06          # relative depth jump to a neighbour that makes a pixel an edge
HOLE_PROBABILITY = 0.5


def rgb_noise(rgb: np.ndarray, rng: np.random.Generator, *, intensity: float = RGB_INTENSITY) -> np.ndarray:
    """``uint8 (H, W, 3)`` with additive Gaussian noise of std ``intensity`` (of full scale)."""
    noise = rng.standard_normal(rgb.shape, dtype=np.float32)
    noise *= intensity * 255.0
    noise += rgb
    return np.clip(noise, 0.0, 255.0, out=noise).astype(np.uint8)


def clip_depth(depth: np.ndarray) -> np.ndarray:
    """Depth clipped to the sensor's range; NaN (nothing measured) stays NaN."""
    return np.clip(depth, MIN_DEPTH, MAX_DEPTH).astype(np.float32)


def depth_edges(depth: np.ndarray, *, jump: float = EDGE_JUMP) -> np.ndarray:
    """``bool (H, W)``: pixels whose 4-neighbour differs by more than ``jump`` times their depth."""
    d = np.nan_to_num(depth, nan=0.0)
    edge = np.zeros(d.shape, dtype=bool)
    dv = np.abs(np.diff(d, axis=0)) > jump * np.minimum(d[1:], d[:-1]).clip(min=1e-3)
    dh = np.abs(np.diff(d, axis=1)) > jump * np.minimum(d[:, 1:], d[:, :-1]).clip(min=1e-3)
    edge[1:] |= dv
    edge[:-1] |= dv
    edge[:, 1:] |= dh
    edge[:, :-1] |= dh
    return edge


def _jitter(rng: np.random.Generator, shape: tuple[int, int], axis: int) -> np.ndarray:
    """Pixel indices along ``axis`` moved by round(N(0, JITTER_SIGMA)), ``intp (H, W)``.

    At sigma 0.25 px the rounded offset is -1, 0 or +1 (|N| > 1.5 px has probability ~1e-9),
    so it is drawn as a three-way choice: cheaper than normals.
    """
    n = shape[axis]
    u = rng.random(shape, dtype=np.float32)
    base = np.arange(n)[:, None] if axis == 0 else np.arange(n)[None, :]
    step = (u > 1.0 - _SHIFT_P / 2).astype(np.intp) - (u < _SHIFT_P / 2).astype(np.intp)
    return np.clip(base + step, 0, n - 1)


# P(|N(0, 0.25)| > 0.5): the chance that a pixel reads a neighbour along one axis.
_SHIFT_P = 0.0455


def depth_noise(depth: np.ndarray, rng: np.random.Generator, *, hole_probability: float = HOLE_PROBABILITY) -> np.ndarray:
    """``float32 (H, W)`` metres: jitter, disparity noise and quantisation, holes at edges, clipping."""
    h, w = depth.shape
    d = depth[_jitter(rng, (h, w), 0), _jitter(rng, (h, w), 1)]
    disparity = np.float32(DISPARITY_BASE) / np.maximum(d, np.float32(1e-3))
    disparity += rng.standard_normal((h, w), dtype=np.float32) * np.float32(DISPARITY_SIGMA)
    disparity = np.maximum(np.rint(disparity * np.float32(DISPARITY_STEPS)), 1.0) / np.float32(DISPARITY_STEPS)
    out = np.float32(DISPARITY_BASE) / disparity
    out[np.isnan(d)] = np.nan
    holes = depth_edges(depth) & (rng.random((h, w), dtype=np.float32) < hole_probability)
    out[holes] = np.nan
    return clip_depth(out)
