"""Recording a node's outputs to an mcap bag while it runs (the ``record`` parameter).

The VO node writes what it publishes (``cvo/displacement``, ``odom``, ``/diagnostics``) and the
model updates it hears (``cvo/model_updated``), and the stream's ground truth when there is
one (``ground_truth/pose``, so that ``evo_ape bag2 BAG ground_truth/pose odom`` compares
within one bag), to a rosbag2 folder (mcap, zstd) through ``bagio.BagWriter``. Foxglove opens
it beside the input bag; evo's ``bag2`` / ``mcap`` commands and ``cvo_ros.bagio`` read it.

Log times are the stream's: a stamped output is logged at its header stamp (the frame's), and
diagnostics and model updates at the newest frame stamp recorded so far (the node's clock
before the first one), so that input and output share one time line when opened together.

``open_recorder("")`` is a ``NullRecorder``: the node calls the same methods either way.
"""

from __future__ import annotations

import threading
from pathlib import Path

from ..errors import ConfigError


def _typename(msg) -> str:
    """``pkg/msg/Name`` of an rclpy message (``nav_msgs.msg._odometry.Odometry`` -> ``nav_msgs/msg/Odometry``)."""
    cls = type(msg)
    return f"{cls.__module__.split('.')[0]}/msg/{cls.__name__}"


class NullRecorder:
    """Records nothing (``record`` left empty)."""

    path = None

    def write(self, topic: str, msg, stamp_ns: int | None = None) -> None:
        pass

    def close(self) -> None:
        pass


class OutputRecorder:
    """Writes rclpy messages to a new mcap bag at ``path``; thread-safe (the VO node publishes
    from its inference thread and its executor thread). ``clock_ns`` gives the log time of
    messages written without a stamp before any stamped one."""

    def __init__(self, path, *, clock_ns, log=print):
        from ..bagio import BagWriter

        self.path = Path(path)
        if self.path.exists():
            raise ConfigError(f"record: {self.path} exists; name a new bag (nothing is overwritten)")
        self.path.parent.mkdir(parents=True, exist_ok=True)
        # The model updates' connection notes transient local QoS, as the topic is offered live.
        self._writer = BagWriter(self.path, storage="mcap", compression="zstd").open()
        self._clock_ns = clock_ns
        self._log = log
        self.error: str | None = None
        self._lock = threading.Lock()
        self._stream_ns: int | None = None
        self._closed = False

    @property
    def counts(self) -> dict[str, int]:
        with self._lock:
            return dict(self._writer.counts)

    def write(self, topic: str, msg, stamp_ns: int | None = None) -> None:
        """Record ``msg`` on ``topic`` at ``stamp_ns`` (default: the newest stream stamp)."""
        from rclpy.serialization import serialize_message

        data = serialize_message(msg)
        with self._lock:
            if self._closed:
                return
            if stamp_ns is None:
                stamp_ns = self._stream_ns if self._stream_ns is not None else int(self._clock_ns())
            else:
                self._stream_ns = max(int(stamp_ns), self._stream_ns or 0)
            try:
                self._writer.write_raw(topic, _typename(msg), data, int(stamp_ns))
            except Exception as err:  # noqa: BLE001 - a full disk must not stop the odometry: recording stops
                self.error = f"{type(err).__name__}: {err}"
                self._closed = True
                self._writer.abort()
                self._log(f"recording to {self.path} stopped: {self.error}")

    def close(self) -> None:
        with self._lock:
            if not self._closed:
                self._closed = True
                self._writer.close()


def open_recorder(path: str, node):
    """The recorder a node's ``record`` parameter asks for: ``NullRecorder`` when empty."""
    if not path:
        return NullRecorder()
    return OutputRecorder(path, clock_ns=lambda: node.get_clock().now().nanoseconds, log=node.get_logger().error)


def record_ground_truth(node, recorder, topic: str, qos) -> None:
    """Subscribe ``node`` to the ground-truth poses (when the stream has them) into ``recorder``."""
    if isinstance(recorder, NullRecorder):
        return
    from geometry_msgs.msg import PoseStamped

    from ..bagio import convert

    name = node.resolve_topic_name(topic)
    node.create_subscription(PoseStamped, topic,
                             lambda msg: recorder.write(name, msg, convert.stamp_to_ns(msg.header.stamp)), qos)
