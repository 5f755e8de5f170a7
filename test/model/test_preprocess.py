"""Frames -> stored form -> input tensor."""

from __future__ import annotations

import numpy as np
import pytest

from cvo_ros.model.preprocess import pack, prepare_frame
from cvo_ros.types import metres_to_millimetres


def test_depth_to_mm_marks_invalid_as_zero():
    mm = metres_to_millimetres(np.array([[np.nan, 0.0, 1.25, 100.0, -1.0]], np.float32))
    assert mm.dtype == np.uint16
    assert mm.tolist() == [[0, 0, 1250, 65535, 0]]


def test_depth_units_have_one_rounding_rule():
    """The nearest millimetre (np.rint), under half a millimetre or +inf invalid; back: 0 -> NaN."""
    from cvo_ros.types import millimetres_to_metres

    mm = metres_to_millimetres(np.array([0.0025, 0.0035, 0.0004, np.inf], np.float32))
    assert mm.tolist() == [2, 4, 0, 0]
    back = millimetres_to_metres(np.array([0, 1250, 65535], np.uint16))
    assert np.isnan(back[0]) and back.dtype == np.float32 and back[1:].tolist() == [1.25, np.float32(65.535)]
    np.testing.assert_array_equal(metres_to_millimetres(back)[1:], [1250, 65535])


def test_prepare_resizes_both_images():
    rgb = np.random.default_rng(0).integers(0, 256, (192, 341, 3), dtype=np.uint8)
    depth = np.full((192, 341), 2.0, np.float32)
    depth[:, :10] = np.nan
    r, d = prepare_frame(rgb, depth, width=128, height=72)
    assert r.shape == (72, 128, 3) and r.dtype == np.uint8
    assert d.shape == (72, 128) and d.dtype == np.uint16
    # Nearest-neighbour depth: only values that existed (no blending across the invalid edge).
    assert set(np.unique(d).tolist()) <= {0, 2000}


def test_prepare_refuses_wrong_shapes():
    with pytest.raises(ValueError, match="RGB"):
        prepare_frame(np.zeros((4, 4), np.uint8), np.zeros((4, 4), np.float32), width=2, height=2)


def test_pack_layout_and_normalisation():
    rgb_a = np.full((1, 2, 3, 3), 255, np.uint8)
    rgb_b = np.zeros((1, 2, 3, 3), np.uint8)
    rgb_b[..., 1] = 51
    depth_a = np.array([[[0, 100, 10000], [5050, 20000, 1]]], np.uint16)
    depth_b = np.full((1, 2, 3), 10000, np.uint16)
    x = pack(rgb_a, depth_a, rgb_b, depth_b).numpy()
    assert x.shape == (1, 8, 2, 3) and x.dtype == np.float32
    np.testing.assert_allclose(x[0, :3], 1.0)
    np.testing.assert_allclose(x[0, 3], [[0.0, 0.0, 1.0], [0.5, 1.0, 0.0]], atol=1e-6)
    np.testing.assert_allclose(x[0, 5], 0.2, atol=1e-6)
    np.testing.assert_allclose(x[0, 4], 0.0)
    np.testing.assert_allclose(x[0, 7], 1.0)
