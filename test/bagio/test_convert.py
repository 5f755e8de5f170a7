"""Converters on real rclpy messages (what the live nodes receive) and on malformed input."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from geometry_msgs.msg import PoseStamped, PoseWithCovarianceStamped, TwistStamped
from nav_msgs.msg import Odometry
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import CameraInfo, CompressedImage, Image

from cvo_ros.bagio import convert as cv
from cvo_ros.errors import MessageError
from cvo_ros.geometry import yaw_to_quaternion
from cvo_ros.types import Action, Intrinsics

H, W = 4, 5
RNG = np.random.default_rng(1)
RGB = RNG.integers(0, 256, (H, W, 3), dtype=np.uint8)
DEPTH = RNG.uniform(0.3, 8.0, (H, W)).astype(np.float32)


def rclpy_image(array, encoding, *, pad=0, bigendian=False, stamp=(3, 500)):
    """An rclpy Image as a camera driver fills it: bytes rows, optionally padded."""
    msg = Image()
    msg.header.stamp.sec, msg.header.stamp.nanosec = stamp
    msg.header.frame_id = "cam"
    msg.height, msg.width = array.shape[:2]
    msg.encoding = encoding
    msg.is_bigendian = int(bigendian)
    if bigendian:
        array = array.astype(array.dtype.newbyteorder(">"))
    rows = np.ascontiguousarray(array).reshape(array.shape[0], -1).view(np.uint8)
    rows = np.pad(rows, ((0, 0), (0, pad)))
    msg.step = rows.shape[1]
    msg.data = rows.tobytes()
    return msg


def to_rclpy(msg, cls):
    """A rosbags message through CDR into the rclpy class: what a player publishing bag bytes delivers."""
    return deserialize_message(bytes(cv.typestore().serialize_cdr(msg, msg.__msgtype__)), cls)


@pytest.mark.parametrize("encoding,array,expected", [
    ("rgb8", RGB, RGB),
    ("bgr8", RGB[..., ::-1], RGB),
    ("mono8", RGB[..., 0], RGB[..., 0]),
    ("32FC1", DEPTH, DEPTH),
    ("16UC1", cv.metres_to_millimetres(DEPTH), cv.metres_to_millimetres(DEPTH)),
    ("rgba8", np.concatenate([RGB, np.full((H, W, 1), 255, np.uint8)], axis=2), RGB),
    ("bgra8", np.concatenate([RGB[..., ::-1], np.full((H, W, 1), 7, np.uint8)], axis=2), RGB),
    ("mono16", cv.metres_to_millimetres(DEPTH), cv.metres_to_millimetres(DEPTH)),
])
@pytest.mark.parametrize("pad", [0, 3])
def test_rclpy_images(encoding, array, expected, pad):
    if pad and encoding in ("32FC1", "16UC1", "mono16"):
        pad = 4  # padding stays a multiple of the element size
    msg = rclpy_image(array, encoding, pad=pad)
    out = cv.image_to_numpy(msg)
    np.testing.assert_array_equal(out, expected)
    assert out.dtype == expected.dtype


def test_rclpy_image_is_a_view_and_big_endian_is_read():
    msg = rclpy_image(RGB, "rgb8")
    out = cv.image_to_numpy(msg)
    assert np.shares_memory(out, np.frombuffer(msg.data, np.uint8))  # no copy of the pixels
    big = rclpy_image(DEPTH, "32FC1", bigendian=True)
    np.testing.assert_array_equal(cv.image_to_numpy(big), DEPTH)


def test_rosbags_builders_decode_in_rclpy():
    """Bytes written by our builders are what rclpy expects, and decode to the same values."""
    img = to_rclpy(cv.image_msg(RGB, encoding="bgr8", stamp_ns=7_000_000_001, frame_id="cam"), Image)
    assert (img.header.stamp.sec, img.header.stamp.nanosec, img.encoding) == (7, 1, "bgr8")
    np.testing.assert_array_equal(cv.image_to_numpy(img), RGB)

    depth = to_rclpy(cv.compressed_depth_msg(DEPTH, stamp_ns=5, frame_id="cam"), CompressedImage)
    np.testing.assert_allclose(cv.compressed_depth_to_numpy(depth), DEPTH, atol=6e-4)

    intr = Intrinsics(W, H, 3.0, 3.5, 2.0, 1.5, "cam_opt")
    info = to_rclpy(cv.camera_info_msg(intr, stamp_ns=5), CameraInfo)
    assert cv.camera_info_to_intrinsics(info) == intr

    odom = to_rclpy(cv.odometry_msg([1.0, 2.0, -0.5], stamp_ns=5, pose_covariance=[0.1, 0.2, 0.3]), Odometry)
    np.testing.assert_allclose(cv.pose_to_xyyaw(odom), [1.0, 2.0, -0.5])
    np.testing.assert_allclose(np.diag(cv.covariance_to_numpy(odom))[[0, 1, 5]], [0.1, 0.2, 0.3])


def test_rclpy_compressed_images():
    ok, png = cv2.imencode(".png", cv2.cvtColor(RGB, cv2.COLOR_RGB2BGR))
    assert ok
    msg = CompressedImage()
    msg.format = "rgb8; png compressed bgr8"
    msg.data = png.tobytes()
    np.testing.assert_array_equal(cv.compressed_to_numpy(msg), RGB)

    # compressedDepth as the C++ plugin fills it: ConfigHeader, then a 16-bit PNG of millimetres.
    mm = cv.metres_to_millimetres(DEPTH)
    ok, png16 = cv2.imencode(".png", mm)
    msg = CompressedImage()
    msg.format = "16UC1; compressedDepth png"
    msg.data = cv.COMPRESSED_DEPTH_HEADER.pack(cv.DEPTH_FORMAT_PNG, 0.0, 0.0) + png16.tobytes()
    np.testing.assert_allclose(cv.compressed_depth_to_numpy(msg), mm / 1000.0, rtol=1e-6)


def test_compressed_depth_32fc1_inverse_quantisation():
    """The 32FC1 kind is decoded with the header's parameters: depth = A / (q - B)."""
    quant_a, quant_b = 100.0 * 101.0, 1.0 - 100.0 * 101.0 / 10.0
    q = np.array([[0, 2000], [3000, 60000]], dtype=np.uint16)
    ok, png = cv2.imencode(".png", q)
    msg = CompressedImage()
    msg.format = "32FC1; compressedDepth png"
    msg.data = cv.COMPRESSED_DEPTH_HEADER.pack(cv.DEPTH_FORMAT_PNG, quant_a, quant_b) + png.tobytes()
    out = cv.compressed_depth_to_numpy(msg)
    assert np.isnan(out[0, 0])
    np.testing.assert_allclose(out.reshape(-1)[1:], quant_a / (q.reshape(-1)[1:] - quant_b), rtol=1e-6)


def test_rclpy_poses_and_commands():
    qx, qy, qz, qw = yaw_to_quaternion(1.25)
    ps = PoseStamped()
    ps.pose.position.x, ps.pose.position.y = 3.0, -1.0
    ps.pose.orientation.z, ps.pose.orientation.w = float(qz), float(qw)
    np.testing.assert_allclose(cv.pose_to_xyyaw(ps), [3.0, -1.0, 1.25])
    pc = PoseWithCovarianceStamped()
    pc.pose.pose = ps.pose
    pc.pose.covariance = np.eye(6).reshape(-1)
    np.testing.assert_allclose(cv.pose_to_xyyaw(pc), [3.0, -1.0, 1.25])
    np.testing.assert_array_equal(cv.covariance_to_numpy(pc), np.eye(6))
    tw = TwistStamped()
    for (lin, ang), action in [((0.25, 0.0), Action.FORWARD), ((0.0, 0.52), Action.LEFT),
                               ((0.0, -0.52), Action.RIGHT), ((0.0, 0.0), Action.STOP)]:
        tw.twist.linear.x, tw.twist.angular.z = lin, ang
        assert cv.twist_to_action(tw) is action
    tw.header.stamp.sec, tw.header.stamp.nanosec = 2, 3
    assert cv.header_stamp(tw) == 2_000_000_003
    tw.twist.angular.z = float("nan")
    with pytest.raises(MessageError, match=r"not finite.*topic action, stamp 2000000003"):
        cv.twist_to_action(tw, topic="action")


def test_depth_to_metres():
    mm = np.array([[0, 1000], [2500, 65535]], dtype=np.uint16)
    m = cv.depth_to_metres(mm)
    assert m.dtype == np.float32 and np.isnan(m[0, 0])
    np.testing.assert_allclose(m.reshape(-1)[1:], [1.0, 2.5, 65.535], rtol=1e-6)
    assert cv.depth_to_metres(DEPTH) is DEPTH  # float32 passes through without a copy
    with pytest.raises(MessageError, match="float32 metres or uint16"):
        cv.depth_to_metres(np.zeros((2, 2), np.int32))


def test_unknown_encoding_names_topic_and_stamp():
    msg = rclpy_image(RGB, "rgb8")
    msg.encoding = "yuv422"
    match = r"unknown image encoding 'yuv422'.*topic rgb/image, stamp 3000000500"
    with pytest.raises(MessageError, match=match) as err:
        cv.image_to_numpy(msg, topic="rgb/image")
    assert (err.value.topic, err.value.stamp) == ("rgb/image", 3_000_000_500)
    with pytest.raises(MessageError, match="cannot write image encoding"):
        cv.image_msg(RGB, encoding="yuv422", stamp_ns=1, frame_id="c")


@pytest.mark.parametrize("step,trim", [(W * 3 - 1, 0), (W * 3, 1), (W * 3 + 1, 0)])
def test_size_that_does_not_match_step(step, trim):
    msg = rclpy_image(RGB, "rgb8")
    msg.step = step
    if trim:
        msg.data = bytes(msg.data)[:-trim]
    with pytest.raises(MessageError, match=r"step .* stamp 3000000500"):
        cv.image_to_numpy(msg, topic="rgb/image")


def test_malformed_compressed_and_camera_info():
    msg = CompressedImage()
    msg.format = "jpeg"
    msg.data = b"not a jpeg"
    with pytest.raises(MessageError, match="cannot decode compressed image"):
        cv.compressed_to_numpy(msg, topic="rgb/image/compressed")
    msg.format = "16UC1; compressedDepth rvl"
    msg.data = cv.COMPRESSED_DEPTH_HEADER.pack(cv.DEPTH_FORMAT_RVL, 0.0, 0.0) + b"\0" * 8
    with pytest.raises(MessageError, match="RVL is not supported"):
        cv.compressed_depth_to_numpy(msg)
    msg.data = b"\0" * 5
    with pytest.raises(MessageError, match="too short"):
        cv.compressed_depth_to_numpy(msg)
    with pytest.raises(MessageError, match="invalid K"):
        cv.camera_info_to_intrinsics(CameraInfo())
    with pytest.raises(MessageError, match="16UC1 image needs uint16 values, got float32"):
        cv.image_msg(DEPTH, encoding="16UC1", stamp_ns=1, frame_id="c")  # metres would become millimetres
    with pytest.raises(MessageError, match="rgb8 image needs uint8"):
        cv.image_msg(RGB.astype(np.int64), encoding="rgb8", stamp_ns=1, frame_id="c")
    np.testing.assert_array_equal(cv.image_to_numpy(cv.image_msg(DEPTH.astype(np.float64), encoding="32FC1",
                                                                 stamp_ns=1, frame_id="c")), DEPTH)
    with pytest.raises(MessageError, match=r"\(H, W, 3\)"):
        cv.image_msg(RGB[..., 0], encoding="rgb8", stamp_ns=1, frame_id="c")


def test_one_stamp_conversion_for_rosbags_and_rclpy():
    from builtin_interfaces.msg import Time

    from cvo_ros.geometry import planar_covariance

    for stamp in (cv.ns_to_stamp(7_000_000_001), cv.ns_to_stamp(7_000_000_001, Time)):
        assert (stamp.sec, stamp.nanosec) == (7, 1) and cv.stamp_to_ns(stamp) == 7_000_000_001
    assert isinstance(cv.ns_to_stamp(5, Time), Time)
    # The planar covariance fills an rclpy message's covariance field as it is.
    pc = PoseWithCovarianceStamped()
    pc.pose.covariance = planar_covariance([0.1, 0.2, 0.3]).ravel()
    np.testing.assert_array_equal(cv.covariance_to_numpy(pc), planar_covariance([0.1, 0.2, 0.3]))
