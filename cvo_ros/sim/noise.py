"""Sensor noise: Gaussian noise on colour, a Redwood-like model on depth.

Colour (Habitat's Gaussian noise model): ``rgb / 255 + N(0, intensity)``, clipped, intensity
0.1. Depth (after Habitat's Redwood model, without its scanned distortion table): every pixel
reads a neighbour jittered by N(0, 0.25 px); depth is turned into disparity ``35.130 / d``,
perturbed by N(0, 0.027778) and quantised to 1/8 disparity units, which gives the error's
growth with the square of the distance; near depth discontinuities pixels drop out (NaN) with
probability ``hole_probability``. Depth is finally clipped to 0.1 .. 10 m.

``rgb_noise`` / ``depth_noise`` draw fresh samples; ``NoiseBank`` applies the same models from
pre-drawn samples, fast enough for the generator.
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
    for a, b, edge_a, edge_b in ((d[1:], d[:-1], edge[1:], edge[:-1]),
                                 (d[:, 1:], d[:, :-1], edge[:, 1:], edge[:, :-1])):
        near = np.minimum(a, b)
        np.maximum(near, np.float32(1e-3), out=near)
        near *= np.float32(jump)
        jumps = np.abs(a - b) > near
        edge_a |= jumps
        edge_b |= jumps
    return edge


# P(|N(0, 0.25)| > 0.5): the chance that a pixel reads a neighbour along one axis. At sigma
# 0.25 px the rounded offset is -1, 0 or +1 (|N| > 1.5 px has probability ~1e-9), so it is
# drawn as a three-way choice: cheaper than normals.
_SHIFT_P = 0.0455


def _shifts(u: np.ndarray) -> np.ndarray:
    """Uniform [0, 1) samples -> pixel offsets -1 / 0 / +1 of the rounded jitter."""
    return (u > 1.0 - _SHIFT_P / 2).astype(np.int8) - (u < _SHIFT_P / 2).astype(np.int8)


def _apply_depth_noise(depth, shift_i, shift_j, disparity_noise, uniform, hole_probability) -> np.ndarray:
    # In place where it can be: this runs on every frame the generator writes (about a third less
    # time than one fresh array per step). NaN depth stays NaN through every step.
    h, w = depth.shape
    padded = np.pad(depth, 1, mode="edge")  # a neighbour off the image reads the border pixel: clipping
    index = np.arange(1, h + 1, dtype=np.int32)[:, None] * np.int32(w + 2) + np.arange(1, w + 1, dtype=np.int32)
    index += shift_i * np.int32(w + 2)
    index += shift_j
    disparity = np.float32(DISPARITY_BASE) / np.maximum(np.take(padded.ravel(), index), np.float32(1e-3))
    disparity += disparity_noise
    disparity *= np.float32(DISPARITY_STEPS)
    np.rint(disparity, out=disparity)
    np.maximum(disparity, 1.0, out=disparity)
    disparity /= np.float32(DISPARITY_STEPS)
    out = np.float32(DISPARITY_BASE) / disparity
    out[(uniform < hole_probability) & depth_edges(depth)] = np.nan
    return clip_depth(out)


def depth_noise(depth: np.ndarray, rng: np.random.Generator, *, hole_probability: float = HOLE_PROBABILITY) -> np.ndarray:
    """``float32 (H, W)`` metres: jitter, disparity noise and quantisation, holes at edges, clipping."""
    shape = depth.shape
    return _apply_depth_noise(
        depth, _shifts(rng.random(shape, dtype=np.float32)), _shifts(rng.random(shape, dtype=np.float32)),
        rng.standard_normal(shape, dtype=np.float32) * np.float32(DISPARITY_SIGMA),
        rng.random(shape, dtype=np.float32), hole_probability)


class NoiseBank:
    """The same noise models, read from pre-drawn samples through random windows.

    Drawing fresh Gaussians for every pixel costs a few milliseconds per 341 x 192 frame, as
    much as rendering it; a window at a random offset into a bank of at least 2^20 samples
    costs a fraction of a millisecond. Each pixel's noise across frames is still a sequence of
    independent-looking draws (the offsets are random); what is given up is independence
    between the windows of one bank, which no learner can exploit without knowing the offsets.
    """

    def __init__(self, rng: np.random.Generator, *, size: int = 1 << 20, rgb_intensity: float = RGB_INTENSITY,
                 hole_probability: float = HOLE_PROBABILITY):
        self.rng = rng
        self.size = int(size)
        self.rgb_intensity = rgb_intensity
        self.hole_probability = hole_probability
        self._banks: dict[str, np.ndarray] = {}

    def _bank(self, name: str, n: int) -> np.ndarray:
        bank = self._banks.get(name)
        if bank is None or len(bank) < 2 * n:
            size = max(self.size, 4 * n)
            if name == "rgb":
                bank = np.rint(self.rng.standard_normal(size, dtype=np.float32) * (self.rgb_intensity * 255.0))
                bank = bank.astype(np.int16)
            elif name == "disparity":
                bank = self.rng.standard_normal(size, dtype=np.float32) * np.float32(DISPARITY_SIGMA)
            elif name == "shift":
                bank = _shifts(self.rng.random(size, dtype=np.float32))
            else:
                bank = self.rng.random(size, dtype=np.float32)
            self._banks[name] = bank
        return bank

    def _window(self, name: str, shape) -> np.ndarray:
        n = int(np.prod(shape))
        bank = self._bank(name, n)
        start = int(self.rng.integers(0, len(bank) - n + 1))
        return bank[start:start + n].reshape(shape)

    def rgb(self, rgb: np.ndarray) -> np.ndarray:
        """``uint8 (H, W, 3)`` with Gaussian noise of std ``rgb_intensity`` of full scale."""
        return np.clip(rgb + self._window("rgb", rgb.shape), 0, 255).astype(np.uint8)

    def depth(self, depth: np.ndarray) -> np.ndarray:
        """``float32 (H, W)`` metres with the Redwood-like noise of :func:`depth_noise`."""
        shape = depth.shape
        return _apply_depth_noise(depth, self._window("shift", shape), self._window("shift", shape),
                                  self._window("disparity", shape), self._window("uniform", shape),
                                  self.hole_probability)
