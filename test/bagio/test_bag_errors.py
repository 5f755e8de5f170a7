"""Broken bags and broken messages raise BagError / MessageError naming the topic and the stamp."""

from __future__ import annotations

import dataclasses
import shutil

import numpy as np
import pytest

from cvo_ros.bagio import BagReader, BagWriter, read_frames, summary, write_frame
from cvo_ros.bagio import convert as cv
from cvo_ros.errors import BagError, MessageError
from cvo_ros.types import Action

P = 100_000_000  # frame period, ns


def _write_images(path, storage, n=40):
    rng = np.random.default_rng(2)
    with BagWriter(path, storage=storage) as writer:
        for i in range(n):
            img = rng.integers(0, 256, (8, 8, 3), dtype=np.uint8)
            writer.write("rgb/image", cv.image_msg(img, encoding="rgb8", stamp_ns=1000 + i, frame_id="c"), 1000 + i)
    return next(f for f in path.iterdir() if f.suffix in (".mcap", ".db3"))


def _truncate(file, fraction):
    data = file.read_bytes()
    file.write_bytes(data[: int(len(data) * fraction)])


def _read_all(path):
    with BagReader(path) as reader:
        return list(reader.messages())


def test_truncated_mcap_names_last_good_topic_and_stamp(tmp_path):
    file = _write_images(tmp_path / "bag", "mcap")
    shutil.copytree(tmp_path / "bag", tmp_path / "cut")
    _truncate(tmp_path / "cut" / file.name, 0.95)  # the footer and summary are gone
    with pytest.raises(BagError, match=r"truncated.*40 messages readable, the last on topic rgb/image at stamp 1039"):
        _read_all(tmp_path / "cut")
    _truncate(tmp_path / "cut" / file.name, 0.3)  # inside the only chunk
    with pytest.raises(BagError, match="no complete message"):
        _read_all(tmp_path / "cut")
    assert len(_read_all(tmp_path / "bag")) == 40  # the original is untouched and fine


def test_truncated_sqlite3(tmp_path):
    file = _write_images(tmp_path / "bag", "sqlite3")
    _truncate(file, 0.95)
    with pytest.raises(BagError, match=r"truncated or malformed after topic rgb/image at stamp \d+"):
        _read_all(tmp_path / "bag")
    _truncate(file, 0.3)
    with pytest.raises(BagError, match="cannot open bag"):
        _read_all(tmp_path / "bag")


def test_not_a_bag(tmp_path):
    with pytest.raises(BagError, match="no such bag"):
        BagReader(tmp_path / "missing").open()
    (tmp_path / "junk.mcap").write_bytes(np.random.default_rng(0).bytes(500))
    with pytest.raises(BagError, match="cannot open bag"):
        _read_all(tmp_path / "junk.mcap")
    (tmp_path / "dir").mkdir()
    (tmp_path / "dir" / "metadata.yaml").write_text("rosbag2_bagfile_information: [unterminated")
    with pytest.raises(BagError, match="cannot open bag"):
        _read_all(tmp_path / "dir")
    reader = BagReader(tmp_path / "dir")
    with pytest.raises(BagError, match="not open"):
        _ = reader.topics


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_undecodable_cdr_names_topic_and_stamp(tmp_path, storage):
    with BagWriter(tmp_path / "bag", storage=storage) as writer:
        writer.write("rgb/image", cv.image_msg(np.zeros((2, 2, 3), np.uint8), encoding="rgb8", stamp_ns=41,
                                               frame_id="c"), 41)
        writer.write_raw("rgb/image", "sensor_msgs/msg/Image", b"\x00\x01\x00\x00\xff\xff", 42)
    with BagReader(tmp_path / "bag") as reader:
        it = reader.messages()
        assert next(it)[1] == 41
        with pytest.raises(MessageError, match=r"cannot deserialise sensor_msgs/msg/Image.*topic rgb/image, stamp 42"):
            next(it)


def _frame_bag(path, bad_at, corrupt):
    """Three frames in the simulator's layout; the rgb image of frame ``bad_at`` is corrupted."""
    rgb, depth = np.zeros((4, 6, 3), np.uint8), np.ones((4, 6), np.float32)

    class Corrupting:  # a writer wrapper that spoils one message on its way in
        def __init__(self, writer):
            self.writer = writer

        def write(self, topic, msg, stamp):
            if topic == "rgb/image" and stamp == bad_at:
                msg = corrupt(msg)
            self.writer.write(topic, msg, stamp)

    with BagWriter(path) as writer:
        for k in range(3):
            write_frame(Corrupting(writer), stamp_ns=(k + 1) * P, rgb=rgb, depth_m=depth, period_ns=P,
                        action=Action.FORWARD if k else None, pose=[k, 0, 0])


@pytest.mark.parametrize("corrupt,match", [
    (lambda m: dataclasses.replace(m, step=m.step + 2), "step"),
    (lambda m: dataclasses.replace(m, encoding="bayer_rggb8"), "unknown image encoding 'bayer_rggb8'"),
])
def test_bad_image_in_bag_names_topic_and_stamp(tmp_path, corrupt, match):
    _frame_bag(tmp_path / "bag", 2 * P, corrupt)
    with pytest.raises(MessageError, match=rf"{match}.*topic rgb/image, stamp {2 * P}") as err:
        list(read_frames(tmp_path / "bag"))
    assert (err.value.topic, err.value.stamp) == ("rgb/image", 2 * P)
    # Lenient reading skips the broken frame; the frame after it cannot pair across the hole.
    frames = list(read_frames(tmp_path / "bag", strict=False))
    assert [f.stamp for f in frames] == [P, 3 * P]
    assert frames[0].episode != frames[1].episode


def _big_bag(path, n=60):
    """Several 1 MiB mcap chunks of incompressible images, as a long recording has."""
    rng = np.random.default_rng(5)
    with BagWriter(path) as writer:
        for i in range(n):
            img = rng.integers(0, 256, (100, 100, 3), dtype=np.uint8)
            writer.write("rgb/image", cv.image_msg(img, encoding="rgb8", stamp_ns=(i + 1) * P, frame_id="c"),
                         (i + 1) * P)
            writer.write("note", cv.string_msg(str(i)), (i + 1) * P + 1)
    return next(path.glob("*.mcap"))


def test_killed_recording_is_recovered_on_request(tmp_path):
    file = _big_bag(tmp_path / "bag")
    whole = [(t, s, bytes(d)) for t, _, s, d in BagReader(tmp_path / "bag").open().raw_messages()]
    # A recorder that dies leaves no metadata.yaml and no mcap summary, and loses its last chunk.
    (tmp_path / "bag" / "metadata.yaml").unlink()
    _truncate(file, 0.8)
    with pytest.raises(BagError, match=r"messages readable, the last on topic \S+ at stamp \d+; .*recover=True"):
        _read_all(tmp_path / "bag")
    with BagReader(tmp_path / "bag", recover=True) as reader:
        assert reader.recovered is not None
        got = [(t, s, bytes(d)) for t, _, s, d in reader.raw_messages()]
        assert 0 < len(got) < len(whole)
        assert got == whole[: len(got)]  # a prefix of the recording, in order, byte for byte
        assert reader.message_count == len(got) and reader.start_ns == P and reader.end_ns == got[-1][1]
        assert reader.topics["rgb/image"] == ("sensor_msgs/msg/Image", sum(t == "rgb/image" for t, _, _ in got))
        notes = [m.data for _, _, m in reader.messages(["/note"])]
        assert notes == [str(i) for i in range(len(notes))]


def test_recover_is_harmless_on_a_sound_bag(tmp_path):
    _big_bag(tmp_path / "bag", n=3)
    with BagReader(tmp_path / "bag", recover=True) as reader:
        assert reader.recovered is None and reader.message_count == 6


def test_read_frames_of_a_killed_recording(tmp_path):
    rng = np.random.default_rng(6)
    depth = np.ones((60, 80), np.float32)
    with BagWriter(tmp_path / "bag") as writer:
        for k in range(90):  # incompressible images: three 1 MiB chunks
            rgb = rng.integers(0, 256, (60, 80, 3), dtype=np.uint8)
            rgb[0, 0, 0] = k
            write_frame(writer, stamp_ns=(k + 1) * P, rgb=rgb, depth_m=depth * (k + 1), period_ns=P,
                        action=Action.LEFT if k else None)
    (tmp_path / "bag" / "metadata.yaml").unlink()
    _truncate(next((tmp_path / "bag").glob("*.mcap")), 0.6)
    with pytest.raises(BagError):
        list(read_frames(tmp_path / "bag"))
    frames = list(read_frames(tmp_path / "bag", recover=True))
    assert 0 < len(frames) < 90
    assert [f.stamp for f in frames] == [(k + 1) * P for k in range(len(frames))]
    assert all(f.rgb[0, 0, 0] == k and f.episode == 0 and f.depth[0, 0] == k + 1 for k, f in enumerate(frames))
    described = summary(tmp_path / "bag", recover=True)
    assert described.frames == len(frames) and described.recovered
    assert any("recovered from a broken bag" in line for line in described.lines())
