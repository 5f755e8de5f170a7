"""Bag I/O: rosbag2 read/write (mcap, sqlite3), message <-> numpy conversion, frame streaming.

Public API::

    from cvo_ros.bagio import BagWriter, BagReader, read_frames, iter_pairs, FrameSync, Pairer, Topics

Message converters live in :mod:`cvo_ros.bagio.convert`.
"""

from .reader import BagReader, TopicInfo
from .topics import Topics
from .writer import BagWriter

__all__ = ["BagReader", "BagWriter", "TopicInfo", "Topics"]
