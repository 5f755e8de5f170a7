"""Bag I/O: rosbag2 read/write (mcap, sqlite3), message <-> numpy conversion, frame streaming.

Public API::

    from cvo_ros.bagio import BagWriter, BagReader, read_frames, iter_pairs, FrameSync, Pairer, Topics

Message converters live in :mod:`cvo_ros.bagio.convert`; the simulator's bag layout in
:mod:`cvo_ros.bagio.layout` (``write_frame``, ``write_scene``).
"""

from .frames import FrameSync, Pairer, SyncStats, bag_stream, iter_pairs, read_frames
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
    "bag_stream",
    "iter_pairs",
    "read_frames",
    "summary",
    "write_frame",
    "write_scene",
]
