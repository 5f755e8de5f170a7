"""Rendering: metric z-depth, and the reprojection of one frame into the next through the true motion."""

from __future__ import annotations

import numpy as np
import pytest

from cvo_ros import geometry
from cvo_ros.sim.generate import build_apartment
from cvo_ros.sim.motion import step
from cvo_ros.sim.planner import OccupancyGrid
from cvo_ros.sim.render import CAMERA_HEIGHT, GLContexts, Renderer, camera_axes, camera_intrinsics
from cvo_ros.sim.scenes import to_mjcf, vertical_fov_deg
from cvo_ros.types import Action

W, H = 128, 72

WALL = """<mujoco><statistic extent="1"/>
<visual><global fovy="{fovy}" offwidth="{w}" offheight="{h}"/><map znear="0.05" zfar="30"/></visual>
<worldbody><light pos="0 0 3"/><geom type="box" size="0.05 5 5" pos="{x} 0 0"/></worldbody></mujoco>"""


def test_depth_is_metric_z_depth():
    with Renderer(WALL.format(w=W, h=H, x=1.0, fovy=vertical_fov_deg(W, H, 70.0)), width=W, height=H) as r:
        _, depth = r.render((0.0, 0.0, 0.0))
        assert np.allclose(depth, 0.95, atol=2e-3)  # a plane facing the camera: z-depth is constant
        _, turned = r.render((0.0, 0.0, 0.4))
    # Turned by 0.4 rad: z-depth of a pixel at bearing b is 0.95 / cos(b + 0.4) * cos(b).
    intr = camera_intrinsics(W, H)
    u = np.arange(W)
    bearing = np.arctan((intr.cx - u) / intr.fx)  # positive to the left
    expected = 0.95 / np.cos(0.4 + bearing) * np.cos(bearing)
    assert np.allclose(turned[H // 2], expected, rtol=5e-3)


def _camera(pose, tilt=(0.0, 0.0, 0.0)):
    """The camera's centre and axes (forward, left, up) in map at base pose ``pose``."""
    dz, roll, pitch = tilt
    return np.array([pose[0], pose[1], CAMERA_HEIGHT + dz]), np.stack(camera_axes(pose[2], roll, pitch))


def _reproject(frame_a, frame_b, pose_a, pose_b, intr, tilt_a, tilt_b):
    """Back-project frame a into the map, project it into frame b (each through its own camera):
    covisible share, median depth difference, median colour difference, colour agreement."""
    (rgb_a, depth_a), (rgb_b, depth_b) = frame_a, frame_b
    v, u = np.mgrid[0:H, 0:W]
    # Optical (x right, y down, z forward) -> the camera's (forward, left, up).
    ray = np.stack([np.ones_like(depth_a), -(u - intr.cx) / intr.fx, -(v - intr.cy) / intr.fy], axis=-1)
    eye_a, axes_a = _camera(pose_a, tilt_a)
    pts = eye_a + (ray * depth_a[..., None]).reshape(-1, 3) @ axes_a
    eye_b, axes_b = _camera(pose_b, tilt_b)
    fwd, left, up = ((pts - eye_b) @ axes_b.T).T
    z = fwd
    u, v = intr.fx * (-left) / z + intr.cx, intr.fy * (-up) / z + intr.cy
    ui, vi = np.rint(u).astype(int), np.rint(v).astype(int)
    inside = np.isfinite(z) & (z > 0.1) & (ui >= 0) & (ui < W) & (vi >= 0) & (vi < H)
    diff = np.abs(depth_b[vi[inside], ui[inside]] - z[inside])
    agree = diff < 0.02 + 0.01 * z[inside]
    col_a = rgb_a.reshape(-1, 3)[inside][agree].astype(int)
    col_b = rgb_b[vi[inside][agree], ui[inside][agree]].astype(int)
    colour_diff = np.abs(col_a - col_b).max(axis=1)
    return inside.mean(), float(np.median(diff)), float(np.median(colour_diff)), float((colour_diff < 25).mean())


TILTS = ((0.03, 0.04, -0.05), (-0.02, -0.03, 0.06))  # a hand-held camera's (dz, roll, pitch) at frames a, b


@pytest.mark.parametrize("motion", [Action.FORWARD, Action.LEFT, Action.RIGHT, "hand-held"])
def test_reprojection_with_noise_off(motion):
    """Back-project frame k-1, move by the ground-truth displacement, project into frame k; a
    hand-held camera's frames, each tilted its own way, through the true motion and tilts (and
    the tilts are visibly tilts: reprojected as if level, the frames disagree)."""
    apt = build_apartment(11, 0)
    grid = OccupancyGrid.build(apt.footprints, apt.size)
    rng = np.random.default_rng(3)
    intr = camera_intrinsics(W, H)
    free = np.argwhere(grid.largest_component())
    level = ((0.0, 0.0, 0.0),) * 2
    checked = 0
    with Renderer(to_mjcf(apt, width=W, height=H), width=W, height=H) as renderer:
        for _ in range(6):
            xy = grid.centre(free[rng.integers(len(free))])
            pose_a = np.array([xy[0], xy[1], rng.uniform(-np.pi, np.pi)])
            if motion == "hand-held":
                pose_b, tilts = geometry.compose(pose_a, [0.05, 0.01, 0.03]), TILTS
            else:  # actuation noise on: the ground truth is the pose the agent really reached
                pose_b, tilts = step(pose_a, motion, apt.footprints, rng).pose, level
            frames = tuple(renderer.render(p, t if any(t) else None) for p, t in zip((pose_a, pose_b), tilts))
            covisible, depth_err, colour_err, colour_ok = _reproject(*frames, pose_a, pose_b, intr, *tilts)
            if covisible < 0.3:
                continue
            checked += 1
            assert depth_err < 0.02, f"median depth difference {depth_err:.4f} m"
            assert colour_err <= 8 and colour_ok > 0.8, (colour_err, colour_ok)
            if tilts is TILTS:
                assert _reproject(*frames, pose_a, pose_b, intr, *level)[3] < colour_ok - 0.1
    assert checked >= 3


def test_a_zero_tilt_renders_as_the_level_camera():
    apt = build_apartment(11, 0)
    grid = OccupancyGrid.build(apt.footprints, apt.size)
    xy = grid.centre(np.argwhere(grid.largest_component())[0])
    with Renderer(to_mjcf(apt, width=W, height=H), width=W, height=H) as renderer:
        level, zero = renderer.render((*xy, 0.7)), renderer.render((*xy, 0.7), (0.0, 0.0, 0.0))
    assert np.abs(level[0].astype(int) - zero[0].astype(int)).max() <= 1
    assert np.nanmax(np.abs(level[1] - zero[1])) < 1e-3


def test_same_pose_renders_identically_and_apartments_look_different():
    a, b = build_apartment(1, 0), build_apartment(2, 0)
    pose = None
    images = []
    for apt in (a, b, a):
        grid = OccupancyGrid.build(apt.footprints, apt.size)
        if pose is None:
            free = np.argwhere(grid.largest_component())
            xy = grid.centre(free[len(free) // 2])
            pose = (xy[0], xy[1], 0.3)
        with Renderer(to_mjcf(apt, width=W, height=H), width=W, height=H) as r:
            images.append(r.render(pose))
    assert np.array_equal(images[0][0], images[2][0])
    assert np.array_equal(images[0][1], images[2][1], equal_nan=True)
    assert np.abs(images[0][0].astype(int) - images[1][0].astype(int)).mean() > 10


def test_culling_geoms_out_of_view_leaves_every_image_as_it_was():
    apt = build_apartment(99, 1)
    grid = OccupancyGrid.build(apt.footprints, apt.size)
    free = np.argwhere(grid.largest_component())
    rng = np.random.default_rng(5)
    poses = [(*grid.centre(free[rng.integers(len(free))]), rng.uniform(-np.pi, np.pi)) for _ in range(12)]
    scene = to_mjcf(apt, width=W, height=H)
    with Renderer(scene, width=W, height=H) as culled, Renderer(scene, width=W, height=H, cull=False) as full:
        drawn = []
        for pose in poses:
            (rgb_a, depth_a), (rgb_b, depth_b) = culled.render(pose), full.render(pose)
            assert np.array_equal(rgb_a, rgb_b)
            assert np.array_equal(depth_a, depth_b, equal_nan=True)
            assert full.geoms_drawn == full.model.ngeom
            drawn.append(culled.geoms_drawn)
    assert np.mean(drawn) < 0.5 * len(apt.boxes)  # most of an apartment is out of any one view


def test_a_context_kept_from_scene_to_scene_renders_as_a_fresh_one():
    a, b = build_apartment(4, 0), build_apartment(5, 1)
    grid = OccupancyGrid.build(a.footprints, a.size)
    free = np.argwhere(grid.largest_component())
    pose = (*grid.centre(free[len(free) // 3]), 1.0)
    with Renderer(to_mjcf(a, width=W, height=H), width=W, height=H) as r:
        fresh = r.render(pose)
    with GLContexts() as contexts:
        for apt in (b, a):  # another scene's textures first, in the same context
            with Renderer(to_mjcf(apt, width=W, height=H), width=W, height=H, gl=contexts.get(W, H)) as r:
                kept = r.render(pose)
        assert contexts.get(W, H) is contexts.get(W, H)
    assert np.array_equal(fresh[0], kept[0])
    assert np.array_equal(fresh[1], kept[1], equal_nan=True)


def test_two_renderers_alive_at_once_each_draw_their_own_scene():
    a, b = build_apartment(0, 0), build_apartment(0, 1)
    grid = OccupancyGrid.build(a.footprints, a.size)
    pose = (*grid.centre(np.argwhere(grid.largest_component())[0]), 0.7)
    with Renderer(to_mjcf(a, width=W, height=H), width=W, height=H) as first:
        alone = first.render(pose)
        with Renderer(to_mjcf(b, width=W, height=H), width=W, height=H) as second:  # its context is current now
            beside = first.render(pose)
            theirs = second.render(pose)
        after = first.render(pose)  # the second one's close freed its own textures, not these
    for image in (beside, after):
        assert np.array_equal(alone[0], image[0]) and np.array_equal(alone[1], image[1], equal_nan=True)
    assert not np.array_equal(alone[0], theirs[0])
