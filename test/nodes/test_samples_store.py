"""The learner's sample store: durable frames, resume after a crash, apartments in order."""

from __future__ import annotations

import numpy as np
import pytest

from cvo_ros.errors import DatasetError
from cvo_ros.nodes.samples import SampleStore
from cvo_ros.types import Action, Frame, Intrinsics, metres_to_millimetres, millimetres_to_metres

CAMERA = Intrinsics(6, 4, 5.1, 5.2, 2.9, 1.8)


def frame(k, episode=0, action=Action.FORWARD):
    rng = np.random.default_rng(k)
    depth = rng.uniform(0.2, 9.0, (4, 6)).astype(np.float32)
    depth[0, 0] = np.nan
    return Frame(stamp=1000 + k, rgb=rng.integers(0, 256, (4, 6, 3), dtype=np.uint8), depth=depth,
                 intrinsics=None if k == 1 else CAMERA, action=None if k == 0 else action,
                 pose=np.array([k * 0.25, 0.0, 0.1 * k]), collision=bool(k % 2), scene="apt", episode=episode,
                 index=k)


def test_frames_round_trip_and_resume_continues_numbering(tmp_path):
    store = SampleStore(tmp_path)
    with pytest.raises(DatasetError, match="no apartment open"):
        store.append(frame(0))
    store.begin("apt")
    for k in range(3):
        store.append(frame(k))
    # A crash mid-write leaves at most a hidden temporary file, never a partial sample.
    (store.current.path / ".f_000003.npz.tmp").write_bytes(b"torn")
    again = SampleStore(tmp_path)           # a restart
    assert again.current is not None and again.current.scene == "apt"
    back = list(again.current.frames())
    assert [f.stamp for f in back] == [1000, 1001, 1002]
    assert back[0].action is None and back[1].action == Action.FORWARD and back[1].collision is True
    # The camera comes back with each frame (the geometric labels align with it), None where none came.
    assert back[0].intrinsics == CAMERA and back[1].intrinsics is None and back[2].intrinsics == CAMERA
    np.testing.assert_array_equal(back[2].rgb, frame(2).rgb)
    np.testing.assert_allclose(back[2].depth, millimetres_to_metres(metres_to_millimetres(frame(2).depth)), equal_nan=True)
    np.testing.assert_allclose(back[2].depth, frame(2).depth, atol=5e-4, equal_nan=True)
    assert np.isnan(back[2].depth[0, 0])
    # Read without images (what pairing needs), or with the images of chosen frames only.
    light = list(again.current.frames(images={1}))
    assert [f.stamp for f in light] == [1000, 1001, 1002] and [f.rgb.size for f in light] == [0, 4 * 6 * 3, 0]
    assert light[0].depth.shape == (0, 0) and light[2].action == Action.FORWARD
    np.testing.assert_array_equal(light[1].rgb, frame(1).rgb)
    assert all(f.rgb.size == 0 for f in again.current.frames(images=False))
    # Frames after the restart start a new episode, numbered after the stored ones.
    again.append(frame(3, episode=0))
    assert [f.episode for f in again.current.frames(images=False)] == [0, 0, 0, 1]
    assert len(again.current) == 4


def test_apartments_close_in_order(tmp_path):
    store = SampleStore(tmp_path)
    a = store.begin("apt/a b")              # unsafe characters are replaced in the folder name
    store.append(frame(0))
    b = store.begin("apt_b")
    assert a.closed and not b.closed and a.path.name == "000_apt_a_b"
    assert [x.seq for x in store.apartments()] == [0, 1]
    assert store.close() == b and b.closed and store.current is None
    assert SampleStore(tmp_path).current is None


def test_apartments_and_frames_count_on_past_1000_and_1000000(tmp_path):
    """Ordered by number, not by name: by name 1000_b came before 999_a, and the next apartment
    took 1000 again (then its folder existed); so would a frame file after f_999999."""
    store = SampleStore(tmp_path)
    store.begin("a")
    store._next_file = 999_999            # as after a million frames, without writing them
    store.append(frame(0))
    store.append(frame(1))
    assert [f.name for f in store.current.frame_files()] == ["f_999999.npz", "f_1000000.npz"]
    again = SampleStore(tmp_path)         # a restart resumes after the last one
    again.append(frame(2))
    assert [f.stamp for f in again.current.frames(images=False)] == [1000, 1001, 1002]
    first = again.close()
    first.path.rename(first.path.with_name("999_a"))
    assert [again.begin(s).seq for s in ("b", "c")] == [1000, 1001]
    again.close()
    assert [(apt.seq, apt.scene) for apt in SampleStore(tmp_path).apartments()] == [(999, "a"), (1000, "b"),
                                                                                   (1001, "c")]
