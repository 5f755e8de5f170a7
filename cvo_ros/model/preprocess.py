"""Frames -> network inputs: the one preprocessing shared by training and inference.

Two steps, both used by the data pipeline (``PairStore``) and by the ``Estimator``, so that a
live node and ``cvo eval`` see bit-identical inputs:

1. ``prepare_frame``: an RGB ``uint8 (H, W, 3)`` image and a depth ``float32 (H, W)`` metres
   image at any resolution -> the stored form at the model resolution: ``uint8 (h, w, 3)`` and
   ``uint16 (h, w)`` millimetres (0 = invalid). RGB is resized with INTER_AREA, depth with
   INTER_NEAREST (averaging depth across edges invents surfaces).
2. ``pack``: stored frames ``(B, h, w, 3)`` / ``(B, h, w)`` for k-1 and k -> one float tensor
   ``(B, 8, h, w)`` = [rgb_{k-1} / 255, depth_{k-1} in 0..1, rgb_k / 255, depth_k in 0..1].
"""

from __future__ import annotations

import numpy as np

from ..types import metres_to_millimetres

DEPTH_MIN_M = 0.1
DEPTH_MAX_M = 10.0
RGB_SCALE = 1.0 / 255.0

NORMALISATION = {
    "rgb": "value / 255",
    "depth": f"clip((metres - {DEPTH_MIN_M}) / ({DEPTH_MAX_M} - {DEPTH_MIN_M}), 0, 1), invalid -> 0",
    "depth_storage": "uint16 millimetres, 0 invalid",
    "channels": ["r_prev", "g_prev", "b_prev", "depth_prev", "r", "g", "b", "depth"],
}


def _depth_table() -> np.ndarray:
    """Normalised depth for every uint16 millimetre value: a single gather per batch."""
    metres = np.arange(65536, dtype=np.float64) / 1000.0
    table = np.clip((metres - DEPTH_MIN_M) / (DEPTH_MAX_M - DEPTH_MIN_M), 0.0, 1.0).astype(np.float32)
    table[0] = 0.0
    return table


_DEPTH_TABLE: np.ndarray | None = None


def depth_table() -> np.ndarray:
    global _DEPTH_TABLE
    if _DEPTH_TABLE is None:  # built on first use, not at import
        _DEPTH_TABLE = _depth_table()
    return _DEPTH_TABLE


def resize_rgb(rgb: np.ndarray, width: int, height: int) -> np.ndarray:
    import cv2

    rgb = np.ascontiguousarray(rgb, dtype=np.uint8)
    if rgb.shape[1] == width and rgb.shape[0] == height:
        return rgb
    interp = cv2.INTER_AREA if rgb.shape[1] >= width else cv2.INTER_LINEAR
    return cv2.resize(rgb, (width, height), interpolation=interp)


def resize_depth_mm(depth_mm: np.ndarray, width: int, height: int) -> np.ndarray:
    import cv2

    depth_mm = np.ascontiguousarray(depth_mm, dtype=np.uint16)
    if depth_mm.shape[1] == width and depth_mm.shape[0] == height:
        return depth_mm
    return cv2.resize(depth_mm, (width, height), interpolation=cv2.INTER_NEAREST)


def prepare_frame(rgb: np.ndarray, depth_m: np.ndarray, *, width: int, height: int) -> tuple[np.ndarray, np.ndarray]:
    """One frame in stored form at the model resolution: (uint8 (h, w, 3), uint16 mm (h, w))."""
    if rgb.ndim != 3 or rgb.shape[2] != 3:
        raise ValueError(f"expected RGB (H, W, 3), got shape {rgb.shape}")
    if depth_m.ndim != 2:
        raise ValueError(f"expected depth (H, W), got shape {depth_m.shape}")
    if depth_m.dtype == np.uint16:  # already millimetres (16UC1)
        mm = depth_m
    else:
        mm = metres_to_millimetres(depth_m)
    return resize_rgb(rgb, width, height), resize_depth_mm(mm, width, height)


def pack(rgb_prev: np.ndarray, depth_prev: np.ndarray, rgb_curr: np.ndarray, depth_curr: np.ndarray,
         *, out=None):
    """Stored frames -> network input.

    rgb_*: uint8 (B, h, w, 3); depth_*: uint16 mm (B, h, w) -> float32 tensor (B, 8, h, w).
    ``out``: a float32 CPU tensor of that shape to fill instead of a new one (its owner must not
    hand it out while it is reused).
    """
    import torch

    b, h, w = np.shape(depth_prev)
    # Allocated by torch (64-byte aligned): a numpy-allocated input (16-byte aligned) measured
    # about 20 % slower through the first convolution.
    if out is not None and tuple(out.shape) == (b, 8, h, w) and out.dtype == torch.float32:
        tensor = out
    else:
        tensor = torch.empty((b, 8, h, w), dtype=torch.float32)
    out = tensor.numpy()
    table = depth_table()
    for offset, rgb, depth in ((0, rgb_prev, depth_prev), (4, rgb_curr, depth_curr)):
        # One numpy pass each, straight into the output (measured about 2x faster than
        # converting in torch through a permuted view).
        np.multiply(np.asarray(rgb, np.uint8).transpose(0, 3, 1, 2), np.float32(RGB_SCALE),
                    out=out[:, offset:offset + 3])
        np.take(table, np.asarray(depth, np.uint16), out=out[:, offset + 3])
    return tensor
