"""Write then read every message kind bagio converts, in both storage formats, field by field."""

from __future__ import annotations

import numpy as np
import pytest

from cvo_ros.bagio import BagReader, BagWriter
from cvo_ros.bagio import convert as cv
from cvo_ros.errors import BagError
from cvo_ros.types import Action, Intrinsics

H, W = 6, 10
STAMP = 1_700_000_123_456_789_012
RNG = np.random.default_rng(0)
RGB = RNG.integers(0, 256, (H, W, 3), dtype=np.uint8)
MONO = RNG.integers(0, 256, (H, W), dtype=np.uint8)
DEPTH = RNG.uniform(0.2, 9.0, (H, W)).astype(np.float32)
DEPTH[0, :3] = np.nan
MM = cv.metres_to_millimetres(DEPTH)
INTR = Intrinsics.from_hfov(W, H, 70.0, frame_id="cam_opt")
POSE = np.array([1.5, -2.25, 2.5])
COV = np.arange(36, dtype=np.float64).reshape(6, 6) * 0.01


def _smooth_rgb():
    # jpeg is lossy: a smooth image keeps its error small and measurable.
    y, x = np.mgrid[0:H, 0:W]
    return np.stack([x * 20, y * 30, 100 + x + y], axis=-1).astype(np.uint8)


def _check_header(msg, frame_id="cam"):
    assert cv.header_stamp(msg) == STAMP
    assert msg.header.frame_id == frame_id


def _image(encoding, array, expected=None):
    def build():
        return cv.image_msg(array, encoding=encoding, stamp_ns=STAMP, frame_id="cam")

    def check(msg):
        _check_header(msg)
        assert (msg.encoding, msg.height, msg.width) == (encoding, H, W)
        np.testing.assert_array_equal(cv.image_to_numpy(msg), array if expected is None else expected)

    return build, check


def _compressed(fmt, array, tol):
    def build():
        return cv.compressed_image_msg(array, format=fmt, stamp_ns=STAMP, frame_id="cam")

    def check(msg):
        _check_header(msg)
        assert fmt in msg.format
        out = cv.compressed_to_numpy(msg)
        assert out.shape == array.shape and out.dtype == np.uint8
        # Mean error: jpeg's chroma subsampling makes single pixels of a tiny image far off,
        # while swapped channels would be off by ~80 on average.
        assert np.abs(out.astype(int) - array).mean() <= tol

    return build, check


def _compressed_depth(encoding, tol):
    def build():
        return cv.compressed_depth_msg(DEPTH, stamp_ns=STAMP, frame_id="cam", encoding=encoding)

    def check(msg):
        _check_header(msg)
        assert msg.format == f"{encoding}; compressedDepth png"
        out = cv.compressed_depth_to_numpy(msg)
        assert out.dtype == np.float32 and out.shape == (H, W)
        np.testing.assert_array_equal(np.isnan(out), np.isnan(DEPTH))
        assert np.nanmax(np.abs(out - DEPTH) / DEPTH) <= tol
        np.testing.assert_array_equal(cv.compressed_to_numpy(msg), out)  # the generic decoder dispatches

    return build, check


def _camera_info():
    def check(msg):
        _check_header(msg, "cam_opt")
        assert cv.camera_info_to_intrinsics(msg) == INTR
        np.testing.assert_allclose(np.asarray(msg.p).reshape(3, 4)[:, :3], INTR.matrix)

    return lambda: cv.camera_info_msg(INTR, stamp_ns=STAMP), check


def _pose():
    def check(msg):
        _check_header(msg, "map")
        np.testing.assert_allclose(cv.pose_to_xyyaw(msg), POSE)

    return lambda: cv.pose_stamped_msg(POSE, stamp_ns=STAMP), check


def _twist():
    def check(msg):
        _check_header(msg, "base_link")
        assert (msg.twist.linear.x, msg.twist.angular.z) == (0.0, Action.RIGHT.command()[1])
        assert cv.twist_to_action(msg) is Action.RIGHT

    return lambda: cv.action_msg(Action.RIGHT, stamp_ns=STAMP), check


def _odometry():
    def check(msg):
        _check_header(msg, "odom")
        assert msg.child_frame_id == "base_link"
        np.testing.assert_allclose(cv.pose_to_xyyaw(msg), POSE)
        np.testing.assert_array_equal(cv.covariance_to_numpy(msg), COV)
        assert (msg.twist.twist.linear.x, msg.twist.twist.angular.z) == (0.25, -0.5)
        np.testing.assert_array_equal(np.diag(np.asarray(msg.twist.covariance).reshape(6, 6))[[0, 1, 5]], [1, 2, 3])

    return (lambda: cv.odometry_msg(POSE, stamp_ns=STAMP, linear_x=0.25, angular_z=-0.5, pose_covariance=COV,
                                    twist_covariance=[1.0, 2.0, 3.0]), check)


def _pose_cov():
    def check(msg):
        _check_header(msg, "base_prev")
        np.testing.assert_allclose(cv.pose_to_xyyaw(msg), POSE)
        np.testing.assert_array_equal(cv.covariance_to_numpy(msg), COV)

    return lambda: cv.pose_with_covariance_stamped_msg(POSE, stamp_ns=STAMP, frame_id="base_prev",
                                                       covariance=COV.reshape(-1)), check


def _string():
    def check(msg):
        assert msg.data == "apt_007 ünïcode"
    return lambda: cv.string_msg("apt_007 ünïcode"), check


def _bool():
    def check(msg):
        assert msg.data is True
    return lambda: cv.bool_msg(True), check


KINDS = {
    "image_rgb8": _image("rgb8", RGB),
    "image_bgr8": _image("bgr8", RGB),
    "image_mono8": _image("mono8", MONO),
    "image_32FC1": _image("32FC1", DEPTH),
    "image_16UC1": _image("16UC1", MM),
    "compressed_jpeg": _compressed("jpeg", _smooth_rgb(), tol=6),
    "compressed_png": _compressed("png", RGB, tol=0),
    "compressed_png_mono": _compressed("png", MONO, tol=0),
    "compressed_depth_16UC1": _compressed_depth("16UC1", tol=3e-3),  # millimetre rounding
    "compressed_depth_32FC1": _compressed_depth("32FC1", tol=0.05),  # inverse-depth quantisation
    "camera_info": _camera_info(),
    "pose_stamped": _pose(),
    "twist_stamped": _twist(),
    "odometry": _odometry(),
    "pose_with_covariance_stamped": _pose_cov(),
    "string": _string(),
    "bool": _bool(),
}


@pytest.mark.parametrize("storage,compression", [("mcap", "zstd"), ("mcap", None), ("sqlite3", "zstd"),
                                                 ("sqlite3", None)])
@pytest.mark.parametrize("kind", sorted(KINDS))
def test_round_trip(tmp_path, storage, compression, kind):
    build, check = KINDS[kind]
    msg = build()
    with BagWriter(tmp_path / "bag", storage=storage, compression=compression) as writer:
        writer.write(f"t/{kind}", msg, STAMP)
        writer.write(f"t/{kind}", build(), STAMP + 7)
    with BagReader(tmp_path / "bag") as reader:
        assert reader.topics == {f"t/{kind}": (msg.__msgtype__, 2)}
        got = list(reader.messages())
    assert [(t, s) for t, s, _ in got] == [(f"t/{kind}", STAMP), (f"t/{kind}", STAMP + 7)]
    for _, _, read in got:
        assert read.__msgtype__ == msg.__msgtype__
        check(read)


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_mixed_topics_in_time_order_and_raw_copy(tmp_path, storage):
    """Messages come back in log-time order; raw CDR copies into a new bag unchanged."""
    order = RNG.permutation(20)
    with BagWriter(tmp_path / "a", storage=storage) as writer:
        for i in order:  # written out of order: the reader sorts by log time
            writer.write("even" if i % 2 == 0 else "odd", cv.string_msg(str(i)), 1000 + int(i))
    with BagReader(tmp_path / "a") as reader:
        assert reader.topics == {"even": ("std_msgs/msg/String", 10), "odd": ("std_msgs/msg/String", 10)}
        assert (reader.start_ns, reader.end_ns, reader.duration_ns, reader.message_count) == (1000, 1019, 19, 20)
        assert [int(m.data) for _, _, m in reader.messages()] == list(range(20))
        assert [int(m.data) for _, _, m in reader.messages(["/odd"])] == list(range(1, 20, 2))
        assert list(reader.messages(["missing"])) == []
        raw = list(reader.raw_messages())
    with BagWriter(tmp_path / "b", storage="mcap") as writer:
        for topic, typename, stamp, data in raw:
            writer.write_raw(topic, typename, data, stamp)
    with BagReader(tmp_path / "b") as reader:
        assert [(t, s, int(m.data)) for t, s, m in reader.messages()] == [
            (t, s, int(cv.typestore().deserialize_cdr(d, ty).data)) for t, ty, s, d in raw]


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_a_bag_s_single_file_is_readable(tmp_path, storage):
    # A sqlite3 bag's messages are compressed one by one, which only its metadata.yaml says.
    with BagWriter(tmp_path / "bag", storage=storage) as writer:
        writer.write("s", cv.string_msg("x"), 5)
    suffix = {"mcap": ".mcap", "sqlite3": ".db3"}[storage]
    with BagReader(next((tmp_path / "bag").glob(f"*{suffix}"))) as reader:
        assert [m.data for _, _, m in reader.messages()] == ["x"]


def test_writer_refuses_misuse(tmp_path):
    with pytest.raises(BagError, match="storage"):
        BagWriter(tmp_path / "x", storage="rosbag1")
    with pytest.raises(BagError, match="compression"):
        BagWriter(tmp_path / "x", compression="lz4")
    with BagWriter(tmp_path / "bag") as writer:
        writer.write("s", cv.string_msg("x"), 5)
        with pytest.raises(BagError, match="not a rosbags message"):
            writer.write("s", "plain str", 6)
        with pytest.raises(BagError, match="already carries std_msgs/msg/String"):
            writer.write("s", cv.bool_msg(True), 7)
    with pytest.raises(BagError, match="exists"):
        BagWriter(tmp_path / "bag")


def test_type_outside_the_jazzy_store_is_read_from_the_bag(tmp_path):
    """A bag with a custom message type: its definition travels in the bag and is used."""
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    store = get_typestore(Stores.ROS2_JAZZY)
    store.register(get_types_from_msg("int32 count\nstring label", "my_pkg/msg/Thing"))
    with Writer(tmp_path / "bag", version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        conn = writer.add_connection("/thing", "my_pkg/msg/Thing", typestore=store)
        writer.write(conn, 5, store.serialize_cdr(store.types["my_pkg/msg/Thing"](count=3, label="x"),
                                                  "my_pkg/msg/Thing"))
    with BagReader(tmp_path / "bag") as reader:
        ((topic, stamp, msg),) = list(reader.messages(["thing"]))  # a leading slash is optional
    assert (topic, stamp, msg.count, msg.label) == ("/thing", 5, 3, "x")
    assert "my_pkg/msg/Thing" not in cv.typestore().types  # the shared store stays pristine


@pytest.mark.parametrize("compression", ["zstd", None])
def test_mcap_is_readable_by_the_reference_mcap_reader(tmp_path, compression):
    """Other tools (ros2 bag's mcap plugin, Foxglove) read our files: check with the mcap library,
    including that zstd really compresses the chunks."""
    from mcap.reader import make_reader

    with BagWriter(tmp_path / "bag", compression=compression) as writer:
        for i in range(5):
            writer.write("rgb/image", cv.image_msg(RGB, encoding="rgb8", stamp_ns=STAMP + i, frame_id="cam"), STAMP + i)
        writer.write("cvo/scene_change", cv.string_msg("apt_001"), STAMP + 9)
    with open(next((tmp_path / "bag").glob("*.mcap")), "rb") as stream:
        reader = make_reader(stream)
        summ = reader.get_summary()
        assert {c.topic: summ.schemas[c.schema_id].name for c in summ.channels.values()} == {
            "rgb/image": "sensor_msgs/msg/Image", "cvo/scene_change": "std_msgs/msg/String"}
        assert {c.message_encoding for c in summ.channels.values()} == {"cdr"}
        assert {ci.compression for ci in summ.chunk_indexes} == {"zstd" if compression else ""}
        assert summ.statistics.message_count == 6
        got = [(ch.topic, msg.log_time, bytes(msg.data)) for _, ch, msg in reader.iter_messages()]
    with BagReader(tmp_path / "bag") as bag:
        assert got == [(t, s, bytes(d)) for t, _, s, d in bag.raw_messages()]


def test_sqlite3_bag_has_the_rosbag2_schema(tmp_path):
    """rosbag2's own sqlite3 plugin reads the topics and messages tables; zstd is per message."""
    import sqlite3

    import yaml

    flat = np.full((48, 64, 3), 90, np.uint8)
    with BagWriter(tmp_path / "bag", storage="sqlite3") as writer:
        for i in range(3):
            msg = cv.image_msg(flat, encoding="rgb8", stamp_ns=STAMP + i, frame_id="cam")
            writer.write("rgb/image", msg, STAMP + i)
    meta = yaml.safe_load((tmp_path / "bag" / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert (meta["version"], meta["storage_identifier"]) == (9, "sqlite3")
    assert (meta["compression_mode"], meta["compression_format"]) == ("message", "zstd")
    db = sqlite3.connect(next((tmp_path / "bag").glob("*.db3")))
    try:
        assert db.execute("SELECT name, type, serialization_format FROM topics").fetchall() == [
            ("rgb/image", "sensor_msgs/msg/Image", "cdr")]
        rows = db.execute("SELECT timestamp, length(data) FROM messages ORDER BY timestamp").fetchall()
    finally:
        db.close()
    assert [r[0] for r in rows] == [STAMP, STAMP + 1, STAMP + 2]
    assert all(size < flat.nbytes / 10 for _, size in rows)  # a flat image compresses to almost nothing


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_latched_topics_are_recorded_transient_local(tmp_path, storage):
    import yaml

    with BagWriter(tmp_path / "bag", storage=storage) as writer:
        writer.write("rgb/camera_info", cv.camera_info_msg(INTR, stamp_ns=STAMP), STAMP)
        writer.write("/cvo/model_updated", cv.string_msg("{}"), STAMP)
        writer.write("/robot1/cvo/model_updated", cv.string_msg("{}"), STAMP)  # under a namespace too
        writer.write("/robot1/xcvo/model_updated", cv.string_msg("{}"), STAMP)  # another name
        writer.write("rgb/image", cv.image_msg(RGB, encoding="rgb8", stamp_ns=STAMP, frame_id="cam"), STAMP)
    meta = yaml.safe_load((tmp_path / "bag" / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    qos = {t["topic_metadata"]["name"]: t["topic_metadata"]["offered_qos_profiles"]
           for t in meta["topics_with_message_count"]}
    assert [(q["durability"], q["depth"], q["reliability"]) for q in qos["rgb/camera_info"]] == [
        ("transient_local", 1, "reliable")]
    assert [(q["durability"], q["depth"]) for q in qos["rgb/image"]] == [("volatile", 10)]
    with BagReader(tmp_path / "bag") as reader:
        assert reader.transient_local("rgb/camera_info") and reader.transient_local("cvo/model_updated")
        assert reader.transient_local("/robot1/cvo/model_updated")
        assert not reader.transient_local("/robot1/xcvo/model_updated")
        assert not reader.transient_local("rgb/image") and not reader.transient_local("missing")


IDL_THING = """module my_pkg {
  module msg {
    struct Thing {
      int32 count;
      my_pkg::msg::Label label;
    };
  };
};
"""
IDL_LABEL = """module my_pkg {
  module msg {
    struct Label {
      string text;
    };
  };
};
"""


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_type_defined_in_idl_is_read_from_the_bag(tmp_path, storage):
    """rosbag2 stores IDL definitions as headed sections (type and dependencies): each is parsed."""
    from rosbags.interfaces import MessageDefinitionFormat
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_types_from_idl, get_typestore

    store = get_typestore(Stores.ROS2_JAZZY)
    store.register({**get_types_from_idl(IDL_LABEL), **get_types_from_idl(IDL_THING)})
    sep = "=" * 80 + "\n"
    msgdef = f"{sep}IDL: my_pkg/msg/Thing\n{IDL_THING}{sep}IDL: my_pkg/msg/Label\n{IDL_LABEL}"
    plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
    with Writer(tmp_path / "bag", version=9, storage_plugin=plugin) as writer:
        conn = writer.add_connection("/thing", "my_pkg/msg/Thing", msgdef=msgdef,
                                     rihs01=store.hash_rihs01("my_pkg/msg/Thing"))
        assert conn.msgdef.format == MessageDefinitionFormat.IDL
        msg = store.types["my_pkg/msg/Thing"](count=3, label=store.types["my_pkg/msg/Label"](text="x"))
        writer.write(conn, 5, store.serialize_cdr(msg, "my_pkg/msg/Thing"))
    with BagReader(tmp_path / "bag") as reader:
        ((topic, stamp, msg),) = list(reader.messages(["thing"]))
    assert (topic, stamp, msg.count, msg.label.text) == ("/thing", 5, 3, "x")
    assert "my_pkg/msg/Thing" not in cv.typestore().types
