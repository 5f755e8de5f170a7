"""The data set the simulator writes: bags in the agreed layout, dataset.yaml, determinism."""

from __future__ import annotations

import numpy as np
import pytest

from cvo_ros import geometry
from cvo_ros.bagio import BagReader, Topics, iter_pairs, read_frames
from cvo_ros.dataset import load_dataset
from cvo_ros.errors import SimError
from cvo_ros.sim import generate_dataset
from cvo_ros.sim.render import camera_intrinsics
from cvo_ros.types import Action

W, H = 64, 36
FRAMES = 40


@pytest.fixture(scope="module")
def small(tmp_path_factory):
    out = tmp_path_factory.mktemp("sim") / "ds"
    generate_dataset(out, apartments=2, frames_per_apartment=FRAMES, seed=3, width=W, height=H, held_out=1,
                     progress=False)
    return out


def _frames(root, apartment_id):
    data = load_dataset(root)
    return list(read_frames(data.bag_path(apartment_id)))


def test_dataset_yaml_holds_splits_held_out_and_statistics(small):
    data = load_dataset(small)
    assert data.width == W and data.height == H and data.seed == 3
    assert len(data.apartments) == 2 and data.held_out == (data.apartments[1].id,)
    assert data.sequence == (data.apartments[0].id,)
    for apt in data.apartments:
        assert apt.frames == FRAMES
        assert (small / "maps" / f"{apt.id}.yaml").is_file() and (small / "maps" / f"{apt.id}.pgm").is_file()
        eps = sorted(apt.split.train + apt.split.val + apt.split.test)
        assert eps == list(range(apt.episodes))  # every episode in exactly one split
        assert apt.stats["total"]["steps"] == FRAMES - apt.episodes  # one pair per step
        assert apt.stats["total"]["steps"] == sum(apt.stats[a]["steps"] for a in ("forward", "left", "right"))
    st = data.statistics
    assert st["frames"] == 2 * FRAMES
    assert st["total"]["steps"] == sum(a.stats["total"]["steps"] for a in data.apartments)
    assert sum(st[a]["share"] for a in ("forward", "left", "right")) == pytest.approx(1.0, abs=1e-3)
    assert 0.0 <= st["total"]["collision_rate"] <= 1.0


def test_bags_follow_the_layout_and_read_back(small):
    data = load_dataset(small)
    apt = data.apartments[0]
    with BagReader(data.bag_path(apt.id)) as reader:
        topics = reader.topics
    t = Topics()
    for name in ("rgb", "depth", "camera_info", "pose", "collision"):
        assert topics[getattr(t, name)].count == FRAMES
    assert topics[t.action].count == FRAMES - apt.episodes
    assert topics[t.scene].count == 1
    frames = _frames(small, apt.id)
    assert len(frames) == FRAMES
    assert {f.scene for f in frames} == {apt.id}
    assert len({f.episode for f in frames}) == apt.episodes
    assert frames[0].intrinsics == camera_intrinsics(W, H)
    assert frames[0].rgb.shape == (H, W, 3) and frames[0].depth.dtype == np.float32
    pairs = list(iter_pairs(frames))
    assert len(pairs) == FRAMES - apt.episodes
    steps = {a: sum(p.action == Action[a.upper()] for p in pairs) for a in ("forward", "left", "right")}
    assert steps == {a: apt.stats[a]["steps"] for a in steps}
    assert sum(p.collision for p in pairs) == apt.stats["total"]["collisions"]
    for p in pairs:
        assert np.allclose(p.target, geometry.relative(p.prev.pose, p.curr.pose))
        if p.action == Action.FORWARD and not p.collision:
            assert 0.1 < p.target[0] < 0.4
        elif p.action in (Action.LEFT, Action.RIGHT):
            assert np.sign(p.target[2]) == (1 if p.action == Action.LEFT else -1)
            assert 0.3 < abs(p.target[2]) < 0.8


def test_same_seed_same_data_other_seed_differs(small, tmp_path):
    generate_dataset(tmp_path / "again", apartments=1, frames_per_apartment=FRAMES, seed=3, width=W, height=H,
                     progress=False)
    generate_dataset(tmp_path / "other", apartments=1, frames_per_apartment=FRAMES, seed=4, width=W, height=H,
                     progress=False)
    a = _frames(small, load_dataset(small).apartments[0].id)
    b = _frames(tmp_path / "again", load_dataset(tmp_path / "again").apartments[0].id)
    c = _frames(tmp_path / "other", load_dataset(tmp_path / "other").apartments[0].id)
    for fa, fb in zip(a, b):
        assert np.array_equal(fa.rgb, fb.rgb) and np.array_equal(fa.depth, fb.depth, equal_nan=True)
        assert np.array_equal(fa.pose, fb.pose) and fa.action == fb.action
    assert not np.array_equal(np.stack([f.rgb for f in a]), np.stack([f.rgb for f in c]))
    assert not np.allclose(np.stack([f.pose for f in a]), np.stack([f.pose for f in c]))


def test_compressed_and_noiseless_bags(tmp_path):
    generate_dataset(tmp_path / "raw", apartments=1, frames_per_apartment=12, seed=5, width=W, height=H,
                     noise=False, progress=False)
    generate_dataset(tmp_path / "cmp", apartments=1, frames_per_apartment=12, seed=5, width=W, height=H,
                     noise=False, compressed=True, progress=False)
    raw = _frames(tmp_path / "raw", load_dataset(tmp_path / "raw").apartments[0].id)
    cmp = _frames(tmp_path / "cmp", load_dataset(tmp_path / "cmp").apartments[0].id)
    with BagReader(load_dataset(tmp_path / "cmp").bag_path(load_dataset(tmp_path / "cmp").ids[0])) as reader:
        assert Topics().rgb_compressed in reader.topics and Topics().rgb not in reader.topics
    assert len(raw) == len(cmp) == 12
    for r, c in zip(raw, cmp):
        assert np.array_equal(r.pose, c.pose)
        # jpeg at quality 75 on textured 64 x 36 frames (every pixel detail): a few grey levels
        assert np.abs(r.rgb.astype(int) - c.rgb.astype(int)).mean() < 12
        valid = np.isfinite(c.depth) & np.isfinite(r.depth)
        assert valid.mean() > 0.95
        assert np.abs(r.depth[valid] - c.depth[valid]).max() < 0.02
    # Without noise, every action moves exactly as commanded unless it collided.
    for p in iter_pairs(raw):
        if not p.collision:
            lin, ang = p.action.command()
            assert np.allclose(p.target, [lin, 0.0, ang], atol=1e-9)


def test_actuation_noise_apart_from_sensor_noise(tmp_path):
    generate_dataset(tmp_path / "a", apartments=1, frames_per_apartment=12, seed=5, width=W, height=H,
                     noise=False, actuation_noise=True, progress=False)
    generate_dataset(tmp_path / "b", apartments=1, frames_per_apartment=12, seed=5, width=W, height=H,
                     actuation_noise=False, progress=False)
    noisy_walk = list(iter_pairs(_frames(tmp_path / "a", load_dataset(tmp_path / "a").ids[0])))
    exact_walk = list(iter_pairs(_frames(tmp_path / "b", load_dataset(tmp_path / "b").ids[0])))
    assert any(not p.collision and abs(p.target[1]) > 1e-6 for p in noisy_walk)
    for p in exact_walk:
        if not p.collision:
            lin, ang = p.action.command()
            assert np.allclose(p.target, [lin, 0.0, ang], atol=1e-9)
    assert "sensor noise off, actuation noise on" in load_dataset(tmp_path / "a").generator


def test_parallel_workers_give_the_same_data(small, tmp_path):
    from cvo_ros.sim.record import Timings

    timings = Timings()
    generate_dataset(tmp_path / "par", apartments=2, frames_per_apartment=FRAMES, seed=3, width=W, height=H,
                     held_out=1, workers=2, progress=False, timings=timings)
    assert (timings.apartments, timings.frames) == (2, 2 * FRAMES)
    assert 0 < timings.setup_per_apartment_s() and timings.render > 0
    serial, par = load_dataset(small), load_dataset(tmp_path / "par")
    assert serial.statistics == par.statistics
    assert [a.split for a in serial.apartments] == [a.split for a in par.apartments]
    a, b = _frames(small, serial.ids[1]), _frames(tmp_path / "par", par.ids[1])
    assert all(np.array_equal(x.rgb, y.rgb) for x, y in zip(a, b))


def test_worker_errors_reach_the_caller(tmp_path, monkeypatch):
    # Spawned workers import mujoco afresh, with the bad backend they inherit.
    monkeypatch.setenv("MUJOCO_GL", "no-such-backend")
    with pytest.raises(SimError, match="MUJOCO_GL"):
        generate_dataset(tmp_path, apartments=2, frames_per_apartment=10, seed=0, width=W, height=H, workers=2,
                         progress=False)


def test_bad_arguments_are_refused(tmp_path):
    with pytest.raises(SimError, match="held_out"):
        generate_dataset(tmp_path, apartments=2, frames_per_apartment=10, seed=0, held_out=2, progress=False)
    with pytest.raises(SimError, match="at least"):
        generate_dataset(tmp_path, apartments=0, frames_per_apartment=10, seed=0, progress=False)


def test_ensure_dataset_makes_what_the_config_names_once(tmp_path):
    from cvo_ros.config import DataConfig
    from cvo_ros.errors import DatasetError
    from cvo_ros.sim import ensure_dataset

    config = DataConfig(path=str(tmp_path / "made"), apartments=2, frames_per_apartment=12, seed=5, width=W,
                        height=H, held_out=1, compressed=True)
    made = ensure_dataset(config)
    assert made.seed == 5 and made.held_out == (made.ids[1],) and [a.frames for a in made.apartments] == [12, 12]
    with BagReader(made.bag_path(made.ids[0])) as reader:
        assert Topics().rgb_compressed in reader.topics
    stamp = made.bag_path(made.ids[0]).stat().st_mtime_ns
    assert ensure_dataset(config).ids == made.ids and made.bag_path(made.ids[0]).stat().st_mtime_ns == stamp
    (tmp_path / "other").mkdir()
    (tmp_path / "other" / "notes.txt").write_text("mine")
    with pytest.raises(DatasetError, match="refusing"):
        ensure_dataset(DataConfig(path=str(tmp_path / "other"), apartments=1, frames_per_apartment=12))
    assert (tmp_path / "other" / "notes.txt").read_text() == "mine"


def test_an_interrupted_regeneration_leaves_no_description_of_its_bags(small, tmp_path, monkeypatch):
    import shutil

    from cvo_ros.errors import DatasetError
    from cvo_ros.sim import generate as gen

    out = tmp_path / "again"
    shutil.copytree(small, out)
    simulate = gen.simulate_apartment

    def interrupted(job, **kwargs):
        if job.index == 1:
            raise KeyboardInterrupt
        return simulate(job, **kwargs)

    monkeypatch.setattr(gen, "simulate_apartment", interrupted)
    with pytest.raises(KeyboardInterrupt):
        generate_dataset(out, apartments=2, frames_per_apartment=FRAMES + 10, seed=3, width=W, height=H, held_out=1,
                         progress=False)
    with pytest.raises(DatasetError, match="not a data set"):
        load_dataset(out)  # the old dataset.yaml would describe bags that are no longer those


def test_ctrl_c_stops_the_workers_apartments_and_starts_no_other(tmp_path, monkeypatch):
    import tqdm

    class Interrupting(tqdm.tqdm):  # Ctrl-C reaches the main process once frames are coming in
        def update(self, n=1):
            if n:
                raise KeyboardInterrupt

    monkeypatch.setattr(tqdm, "tqdm", Interrupting)
    with pytest.raises(KeyboardInterrupt):
        generate_dataset(tmp_path, apartments=3, frames_per_apartment=3000, seed=0, width=16, height=12, workers=2,
                         progress=False)
    # Two workers had an apartment each, and the executor had queued the third for the first free one.
    assert not (tmp_path / "apt_002_s0").exists()
    assert not (tmp_path / "dataset.yaml").exists()
