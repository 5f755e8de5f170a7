"""Hand-made depth scenes for the alignment tests: a walled room with one box, ray-cast in numpy."""

from __future__ import annotations

import math

import numpy as np

from cvo_ros import geometry
from cvo_ros.types import Intrinsics

K = Intrinsics.from_hfov(320, 180, 70.0)
FLOOR, CEILING = -0.88, 1.62          # planes relative to the camera's height


def room_depth(pose, *, intrinsics=K, half=(3.0, 2.0), box=((1.0, 0.6), (1.6, 1.2))) -> np.ndarray:
    """Depth (float32, optical z) seen from ``pose`` (x, y, yaw) in a walled room with one box."""
    h, w = intrinsics.height, intrinsics.width
    u, v = np.meshgrid(np.arange(w), np.arange(h))
    # Ray directions in the level frame with unit forward component: depth = ray parameter.
    d = np.stack([np.ones((h, w)), -(u - intrinsics.cx) / intrinsics.fx, -(v - intrinsics.cy) / intrinsics.fy], -1)
    c, s = math.cos(pose[2]), math.sin(pose[2])
    dx, dy, dz = c * d[..., 0] - s * d[..., 1], s * d[..., 0] + c * d[..., 1], d[..., 2]
    ox, oy = pose[0], pose[1]
    best = np.full((h, w), np.inf)
    with np.errstate(divide="ignore", invalid="ignore"):
        for plane, comp, origin in ((half[0], dx, ox), (-half[0], dx, ox), (half[1], dy, oy), (-half[1], dy, oy),
                                    (FLOOR, dz, 0.0), (CEILING, dz, 0.0)):
            t = (plane - origin) / comp
            best = np.where((t > 1e-6) & (t < best), t, best)
        (x0, y0), (x1, y1) = box
        for plane, comp, origin, other, o_origin, lo, hi in (
                (x0, dx, ox, dy, oy, y0, y1), (x1, dx, ox, dy, oy, y0, y1),
                (y0, dy, oy, dx, ox, x0, x1), (y1, dy, oy, dx, ox, x0, x1)):
            t = (plane - origin) / comp
            hit = other * t + o_origin
            z = dz * t
            inside = (hit >= lo) & (hit <= hi) & (z >= FLOOR) & (z <= 0.3)
            best = np.where(inside & (t > 1e-6) & (t < best), t, best)
    return best.astype(np.float32)


def pair(start, delta, **kw):
    end = geometry.compose(np.asarray(start, float), np.asarray(delta, float))
    return room_depth(start, **kw), room_depth(end, **kw)




def bags_pair(apartment: str, split: str, i: int):
    """Pair ``i`` of an apartment's split of the shipped bags, sensor noise and all ->
    (prev depth, curr depth, intrinsics, true displacement, action)."""
    from pathlib import Path

    from cvo_ros.model.evaluate import native_size, pair_sources

    bags = Path(__file__).resolve().parents[1] / "bags"
    size = native_size([bags])
    (_, _, stores, _), = pair_sources([bags], split=split, apartments=[apartment], sizes=[size])
    store = stores[size]
    return (store.depth[store.prev[i]], store.depth[store.curr[i]], store.intrinsics,
            store.target[i].astype(np.float64), int(store.action[i]))


def bags_slip():
    """The forward step of the shipped bags that ended 0.2 m to the side (apt_000, test pair 11)
    -> (prev depth, curr depth, intrinsics, true displacement)."""
    prev, curr, intrinsics, truth, action = bags_pair("apt_000_s2026", "test", 11)
    assert action == 1 and truth[1] < -0.15          # the pair the tests are about
    return prev, curr, intrinsics, truth
