"""Procedural textures: deterministic per seed, seamless, 1/f-like, and renders that are not flat."""

from __future__ import annotations

import numpy as np
import pytest

from cvo_ros.sim.generate import build_apartment
from cvo_ros.sim.planner import OccupancyGrid
from cvo_ros.sim.render import Renderer
from cvo_ros.sim.scenes import to_mjcf
from cvo_ros.sim.textures import FAMILIES, TILED, flat_share, fractal, texture_image

COLORS = ((0.7, 0.55, 0.4), (0.35, 0.25, 0.2), (0.2, 0.3, 0.6))


@pytest.mark.parametrize("family", FAMILIES)
def test_every_family_is_deterministic_per_seed(family):
    first = texture_image(family, COLORS, 5, 128)
    texture_image.cache_clear()
    again = texture_image(family, COLORS, 5, 128)
    assert first is not again and np.array_equal(first, again)
    assert first.shape == (128, 128, 3) and first.dtype == np.uint8 and not first.flags.writeable
    assert not np.array_equal(first, texture_image(family, COLORS, 6, 128))
    assert first.std() > 3  # something to see


def test_apartments_carry_the_same_textures_from_the_same_seed():
    a = to_mjcf(build_apartment(7, 0), width=64, height=36)
    texture_image.cache_clear()
    b = to_mjcf(build_apartment(7, 0), width=64, height=36)
    c = to_mjcf(build_apartment(7, 1), width=64, height=36)
    assert a.images.keys() == b.images.keys()
    assert all(np.array_equal(a.images[k], b.images[k]) for k in a.images)
    assert not any(np.array_equal(a.images[k], c.images[k]) for k in a.images if k in c.images)


@pytest.mark.parametrize("family", TILED)
def test_tiled_families_have_no_seams(family):
    """Across the wrap-around edge a tiled texture changes no more than it does from some row
    (column) to the next inside: seams, grout and joints are laid on whole periods."""
    img = texture_image(family, COLORS, 3, 256).astype(np.float64)
    for axis in (0, 1):
        inside = np.abs(np.diff(img, axis=axis)).mean(axis=(1 - axis, 2))
        edge = np.abs(img.take(0, axis=axis) - img.take(-1, axis=axis)).mean()
        assert edge <= 1.1 * inside.max() + 1.0, (axis, edge, inside.max())


def test_fractal_power_falls_as_one_over_f_squared():
    """Amplitude 1/f: the radially averaged power spectrum falls with a log-log slope near -2."""
    rng = np.random.default_rng(0)
    size = 256
    power = np.mean([np.abs(np.fft.fft2(fractal(rng, size))) ** 2 for _ in range(4)], axis=0)
    fy, fx = np.meshgrid(np.fft.fftfreq(size) * size, np.fft.fftfreq(size) * size, indexing="ij")
    f = np.hypot(fx, fy)
    bands = np.geomspace(2, 100, 12)
    centres = np.sqrt(bands[:-1] * bands[1:])
    means = [power[(f >= lo) & (f < hi)].mean() for lo, hi in zip(bands[:-1], bands[1:])]
    slope = np.polyfit(np.log(centres), np.log(means), 1)[0]
    assert -2.3 < slope < -1.7, slope


def test_noise_free_renders_are_mostly_textured():
    """The share of pixels under 1 grey level per pixel of gradient (2 px blur) in renders at
    341 x 192; generator 1's builtin textures gave about 0.78 here (bench/sim_texture.py
    measures the goal, <= 0.35, over a data set's frames)."""
    shares = []
    rng = np.random.default_rng(1)
    for index in range(2):
        apt = build_apartment(31, index)
        grid = OccupancyGrid.build(apt.footprints, apt.size)
        free = np.argwhere(grid.largest_component())
        with Renderer(to_mjcf(apt, width=341, height=192), width=341, height=192) as renderer:
            for _ in range(6):
                xy = grid.centre(free[rng.integers(len(free))])
                rgb, _ = renderer.render((xy[0], xy[1], rng.uniform(-np.pi, np.pi)))
                shares.append(flat_share(rgb))
    assert np.mean(shares) < 0.45, shares


def test_flat_share_of_flat_and_of_ramped_images():
    flat = np.full((40, 60, 3), 128, np.uint8)
    assert flat_share(flat) == 1.0
    ramp = np.repeat(np.repeat((np.arange(60) * 3).astype(np.uint8)[None, :, None], 40, 0), 3, 2)
    assert flat_share(ramp) < 0.2  # 3 grey levels per pixel, but for the blurred borders
