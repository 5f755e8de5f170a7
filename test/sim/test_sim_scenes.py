"""Procedural apartments: layout, furniture, looks, determinism."""

from __future__ import annotations

import numpy as np

from cvo_ros.sim.generate import build_apartment
from cvo_ros.sim.planner import OccupancyGrid
from cvo_ros.sim.scenes import AGENT_HEIGHT, to_mjcf


def test_same_seed_same_apartment_other_seeds_differ():
    a, b, c = build_apartment(7, 0), build_apartment(7, 0), build_apartment(8, 0)
    assert to_mjcf(a, width=64, height=36) == to_mjcf(b, width=64, height=36)
    assert to_mjcf(a, width=64, height=36) != to_mjcf(c, width=64, height=36)
    assert a.size != c.size
    assert {m.colors for m in a.materials}.isdisjoint({m.colors for m in c.materials})
    assert {m.seed for m in a.materials}.isdisjoint({m.seed for m in c.materials})
    assert a.lights != c.lights
    assert build_apartment(7, 1).size != a.size  # the next apartment of one data set differs too


def test_rooms_doors_and_furniture():
    kinds = set()
    for i in range(6):
        apt = build_apartment(21, i)
        assert 4 <= len(apt.rooms) <= 10
        assert len(apt.doors) == len(apt.rooms) - 1  # one door per partition wall: a tree of rooms
        area = sum(r.width * r.depth for r in apt.rooms)
        assert abs(area - apt.size[0] * apt.size[1]) < 1e-6  # the rooms tile the footprint
        kinds |= set(apt.furniture)
        # Furniture occludes: some of it is taller than the camera, some lower.
        tops = [b.center[2] + b.half[2] for b in apt.boxes if b.solid]
        assert min(tops) < AGENT_HEIGHT < max(tops)
        # Every room is reachable: the largest free region reaches into all of them.
        grid = OccupancyGrid.build(apt.footprints, apt.size)
        comp = grid.largest_component()
        for room in apt.rooms:
            i0, j0 = grid.cell((room.x0, room.y0))
            i1, j1 = grid.cell((room.x1, room.y1))
            assert comp[i0:i1 + 1, j0:j1 + 1].any(), f"room {room} unreachable in {apt.id}"
    assert len(kinds) >= 5


def test_mjcf_loads_in_mujoco():
    import mujoco

    apt = build_apartment(2, 3)
    scene = to_mjcf(apt, width=64, height=36)
    # The PNG files it names load in plain MuJoCo as they do through the Renderer's images.
    model = mujoco.MjModel.from_xml_string(scene, scene.assets)
    from cvo_ros.sim.render import _compile_with_images

    assert np.array_equal(model.tex_data, _compile_with_images(mujoco, scene, scene.images).tex_data)
    assert model.ntex == len(apt.materials) and set(scene.images) == {m.texture_file for m in apt.materials}
    assert model.ngeom == len(apt.boxes)
    assert model.nlight == len(apt.lights)
    assert model.nmat == len(apt.materials)
    assert model.stat.extent == 1.0
    # Walls turned for their textures still fill exactly the boxes the collision model uses.
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    turned = 0
    for i, box in enumerate(apt.boxes):
        rot = data.geom_xmat[i].reshape(3, 3)
        half_world = np.abs(rot) @ model.geom_size[i]
        turned += not np.allclose(rot, np.eye(3))
        assert np.allclose(half_world, box.half, atol=1e-4), (i, half_world, box.half)
        assert np.allclose(data.geom_xpos[i], box.center, atol=1e-4)
    assert turned > 0


def test_floor_plan_map_marks_walls_and_free_space(tmp_path):
    import yaml

    from cvo_ros.sim.maps import occupancy, write_map
    from cvo_ros.sim.motion import clearance

    apt = build_apartment(3, 0)
    occ = occupancy(apt, resolution=0.05)
    assert occ[0].all() and occ[-1].all() and occ[:, 0].all()  # the outer walls
    ys, xs = np.nonzero(~occ)
    pts = np.stack([(xs + 0.5) * 0.05, (ys + 0.5) * 0.05], axis=-1)
    assert clearance(pts, apt.footprints).min() > 0  # free cells are outside every footprint
    assert 0.5 < (~occ).mean() < 0.97
    meta = yaml.safe_load(write_map(apt, tmp_path).read_text())
    assert meta["resolution"] == 0.05 and meta["origin"] == [0.0, 0.0, 0.0]
    raw = (tmp_path / meta["image"]).read_bytes()
    header = f"P5\n{occ.shape[1]} {occ.shape[0]}\n255\n".encode()
    pixels = np.frombuffer(raw[len(header):], dtype=np.uint8).reshape(occ.shape)
    assert raw.startswith(header) and np.array_equal(pixels[::-1] == 0, occ)
