"""Bag I/O: rosbag2 read/write (mcap, sqlite3), message <-> numpy conversion, frame streaming.

Public API::

    from cvo_ros.bagio import BagWriter, BagReader, read_frames, iter_pairs, FrameSync, Pairer, Topics

    with BagWriter("out", storage="mcap", compression="zstd") as bag:   # or storage="sqlite3"
        bag.write("rgb/image", convert.image_msg(rgb, encoding="rgb8", stamp_ns=t, frame_id="cam"), t)
    with BagReader("out") as bag:
        bag.topics                         # {"rgb/image": TopicInfo("sensor_msgs/msg/Image", 1)}
        for topic, log_time_ns, msg in bag.messages(): ...
    for pair in iter_pairs(read_frames("out")): ...   # Pair(prev, curr, action, target, collision)
    for pair in bag_pairs("out"): ...      # the same, or every consecutive pair of an action-free bag
    summary("out").lines()                 # what a bag holds, for `cvo info`

- :mod:`.convert`: message builders (rosbags objects of the pinned Jazzy store) and decoders
  (rosbags and rclpy objects alike) for Image, CompressedImage (jpeg, png, compressedDepth),
  CameraInfo, PoseStamped, TwistStamped, String, Bool, Odometry, PoseWithCovarianceStamped.
- :mod:`.frames`: :class:`FrameSync` (messages -> frames, shared with the live nodes),
  :class:`Pairer` (frames -> pairs), :func:`read_frames`, :func:`iter_pairs`.
- :mod:`.layout`: the simulator's bag layout (:func:`write_frame`, :func:`write_scene`).
- :mod:`.summary`: :func:`summary` -> :class:`BagSummary`.

Errors: :class:`cvo_ros.errors.BagError` for bags, :class:`cvo_ros.errors.MessageError`
(with ``topic`` and ``stamp``) for one message.
"""

from . import convert
from .frames import FrameSync, Pairer, SyncStats, bag_pairs, bag_stream, has_actions, iter_pairs, read_frames
from .layout import write_frame, write_scene
from .reader import BagReader, TopicInfo
from .summary import BagSummary, summary
from .topics import Topics
from .writer import BagWriter

__all__ = [
    "BagReader",
    "BagSummary",
    "BagWriter",
    "FrameSync",
    "Pairer",
    "SyncStats",
    "TopicInfo",
    "Topics",
    "bag_pairs",
    "bag_stream",
    "convert",
    "has_actions",
    "iter_pairs",
    "read_frames",
    "summary",
    "write_frame",
    "write_scene",
]
