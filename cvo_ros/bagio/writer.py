"""Writing rosbag2 bags (mcap or sqlite3) with the pinned Jazzy type store of rosbags."""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path

from ..errors import BagError, MessageError
from .convert import typestore
from .topics import Topics, names_one_of

STORAGES = ("mcap", "sqlite3")
COMPRESSIONS = ("zstd", None)
# Latched topics of the design's ROS interface: transient local, depth 1.
LATCHED = (Topics().camera_info, Topics().model_updated)


def offered_qos(*, latched: bool):
    """The QoS a recorder notes for a topic: what ``ros2 bag play`` then offers subscribers.

    Reliable, keep last 10 (latched topics: transient local, keep last 1), as the nodes offer
    and ask for them; a transient-local subscriber hears nothing from a volatile player.
    """
    from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime

    infinite = QosTime(9223372036, 854775807)  # rmw's "infinite" duration, as rosbag2 writes it
    return Qos(QosHistory.KEEP_LAST, 1 if latched else 10, QosReliability.RELIABLE,
               QosDurability.TRANSIENT_LOCAL if latched else QosDurability.VOLATILE, infinite, infinite,
               QosLiveliness.AUTOMATIC, infinite, False)


class BagWriter:
    """A rosbag2 writer; use it as a context manager.

    ``storage`` is "mcap" or "sqlite3"; ``compression`` "zstd" compresses mcap chunks (what
    ``ros2 bag record -s mcap --storage-preset-profile zstd_fast`` writes, readable by every
    mcap tool) and sqlite3 messages one by one (rosbag2's message compression mode). A topic's
    connection is made on its first message, from the message's ``__msgtype__``, and records the
    QoS it is offered with (:func:`offered_qos`): transient local for the ``latched`` topics.
    """

    def __init__(self, path, *, storage: str = "mcap", compression: str | None = "zstd",
                 latched: Iterable[str] = LATCHED):
        from rosbags.rosbag2 import CompressionFormat, CompressionMode, StoragePlugin, Writer, WriterError

        if storage not in STORAGES:
            raise BagError(f"unknown bag storage {storage!r} (known: {', '.join(STORAGES)})")
        if compression not in COMPRESSIONS:
            raise BagError(f"unknown bag compression {compression!r} (known: zstd, None)")
        self.path = Path(path)
        self.storage = storage
        self.compression = compression
        self.latched = {t.lstrip("/") for t in latched}
        try:
            self._writer = Writer(self.path, version=Writer.VERSION_LATEST,
                                  storage_plugin=StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3)
            if compression == "zstd":
                mode = CompressionMode.STORAGE if storage == "mcap" else CompressionMode.MESSAGE
                self._writer.set_compression(mode, CompressionFormat.ZSTD)
        except WriterError as err:
            raise BagError(f"{self.path}: cannot create bag: {err}") from err
        self._connections: dict[str, object] = {}
        self._open = False
        self.counts: dict[str, int] = {}

    def open(self) -> BagWriter:
        from rosbags.rosbag2 import WriterError

        try:
            self._writer.open()
        except (WriterError, OSError) as err:
            raise BagError(f"{self.path}: cannot create bag: {err}") from err
        self._open = True
        return self

    def close(self) -> None:
        if self._open:
            self._open = False
            self._writer.close()

    def abort(self) -> None:
        """Stop without finishing the bag (after an error): nothing more is written."""
        if self._open:
            self._open = False
            self._writer.abort()

    def __enter__(self) -> BagWriter:
        return self.open()

    def __exit__(self, exc_type, exc, tb) -> None:
        # Even after an error the bag is closed properly, so that what was written stays readable.
        self.close()

    def _connection(self, topic: str, typename: str):
        conn = self._connections.get(topic)
        if conn is None:
            from rosbags.rosbag2 import WriterError

            if not self._open:
                raise BagError(f"{self.path}: bag is not open (use BagWriter as a context manager)")
            try:
                qos = offered_qos(latched=names_one_of(topic, self.latched))
                conn = self._writer.add_connection(topic, typename, typestore=typestore(), offered_qos_profiles=[qos])
            except (WriterError, KeyError) as err:
                raise MessageError(f"cannot add a connection of type {typename!r}: {err}", topic=topic) from err
            self._connections[topic] = conn
            self.counts[topic] = 0
        elif conn.msgtype != typename:
            raise MessageError(f"topic already carries {conn.msgtype}, not {typename}", topic=topic)
        return conn

    def write(self, topic: str, msg, stamp_ns: int) -> None:
        """Write ``msg`` (a rosbags message of the Jazzy store) on ``topic`` at log time ``stamp_ns``."""
        typename = getattr(msg, "__msgtype__", None)
        if typename is None:
            raise MessageError(f"{type(msg).__name__} is not a rosbags message (no __msgtype__)",
                               topic=topic, stamp=stamp_ns)
        try:
            data = typestore().serialize_cdr(msg, typename)
        except Exception as err:  # rosbags raises assorted errors on malformed fields
            raise MessageError(f"cannot serialise {typename}: {err!r}", topic=topic, stamp=stamp_ns) from err
        self.write_raw(topic, typename, data, stamp_ns)

    def write_raw(self, topic: str, typename: str, cdr: bytes, stamp_ns: int) -> None:
        """Write an already serialised CDR message (as :meth:`BagReader.raw_messages` yields them)."""
        conn = self._connection(topic, typename)
        if not self._open:
            raise BagError(f"{self.path}: bag is not open")
        self._writer.write(conn, int(stamp_ns), cdr)
        self.counts[topic] += 1
