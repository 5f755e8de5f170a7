"""Reading rosbag2 bags (mcap or sqlite3, compressed or not) with the pinned Jazzy type store."""

from __future__ import annotations

from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import NamedTuple

from ..errors import BagError, MessageError
from .convert import typestore


class TopicInfo(NamedTuple):
    typename: str
    count: int


def _normalise(name: str) -> str:
    return name.lstrip("/")


class BagReader:
    """A rosbag2 reader; use it as a context manager.

    ``path`` is a bag folder (with metadata.yaml) or a single .mcap / .db3 file. Storage errors
    (a truncated or malformed file) raise BagError naming the last message read; a message that
    does not deserialise raises MessageError naming its topic and log time.
    """

    def __init__(self, path):
        self.path = Path(path)
        self._reader = None
        self._store = None

    def open(self) -> BagReader:
        from rosbags.rosbag2 import Reader

        if not self.path.exists():
            raise BagError(f"{self.path}: no such bag")
        try:
            reader = Reader(self.path)
            reader.open()
        except Exception as err:  # the storage plugins raise assorted errors on corrupt files
            raise BagError(f"{self.path}: cannot open bag (malformed or truncated?): {err}{self._diagnose()}") from err
        self._reader = reader
        return self

    def _diagnose(self) -> str:
        """Where a broken mcap file stops making sense: its last complete message, if any."""
        files = [self.path] if self.path.suffix == ".mcap" else sorted(self.path.glob("*.mcap"))
        if len(files) != 1 or not files[0].is_file():
            return ""
        from mcap.records import Channel, Chunk, Message
        from mcap.stream_reader import StreamReader, breakup_chunk

        channels, last, count = {}, None, 0
        try:
            with files[0].open("rb") as stream:
                for record in StreamReader(stream, skip_magic=False).records:
                    for rec in breakup_chunk(record) if isinstance(record, Chunk) else (record,):
                        if isinstance(rec, Channel):
                            channels[rec.id] = rec.topic
                        elif isinstance(rec, Message):
                            last, count = (channels.get(rec.channel_id, "?"), rec.log_time), count + 1
        except Exception:  # the first broken record ends the scan: that is what we are looking for
            pass
        if last is None:
            return "; no complete message in it"
        return f"; {count} messages readable, the last on topic {last[0]} at stamp {last[1]}"

    def close(self) -> None:
        if self._reader is not None:
            reader, self._reader = self._reader, None
            reader.close()

    def __enter__(self) -> BagReader:
        return self.open()

    def __exit__(self, exc_type, exc, tb) -> None:
        self.close()

    def _require_open(self):
        if self._reader is None:
            raise BagError(f"{self.path}: bag is not open (use BagReader as a context manager)")
        return self._reader

    @property
    def topics(self) -> dict[str, TopicInfo]:
        """Every topic with its message type and count."""
        return {name: TopicInfo(info.msgtype or "", int(info.msgcount))
                for name, info in self._require_open().topics.items()}

    @property
    def start_ns(self) -> int:
        return int(self._require_open().start_time) if self.message_count else 0

    @property
    def end_ns(self) -> int:
        """The log time of the last message (rosbags' end_time is one past it)."""
        return max(int(self._require_open().end_time) - 1, self.start_ns) if self.message_count else 0

    @property
    def duration_ns(self) -> int:
        return self.end_ns - self.start_ns

    @property
    def message_count(self) -> int:
        return int(self._require_open().message_count)

    def find(self, name: str) -> str | None:
        """The bag's spelling of topic ``name`` (with or without a leading slash), or None."""
        for topic in self._require_open().topics:
            if _normalise(topic) == _normalise(name):
                return topic
        return None

    def _connections(self, topics: Iterable[str] | None):
        reader = self._require_open()
        if topics is None:
            return reader.connections
        wanted = {_normalise(t) for t in topics}
        conns = [c for c in reader.connections if _normalise(c.topic) in wanted]
        # An empty selection means "everything" to rosbags: a filter that matches nothing yields nothing.
        return conns or None

    def raw_messages(self, topics: Iterable[str] | None = None) -> Iterator[tuple[str, str, int, bytes]]:
        """``(topic, typename, log_time_ns, cdr_bytes)`` in log-time order."""
        conns = self._connections(topics)
        if conns is None:
            return
        reader = self._require_open()
        last = None
        try:
            for conn, stamp, data in reader.messages(conns):
                last = (conn.topic, stamp)
                yield conn.topic, conn.msgtype, int(stamp), data
        except BagError:
            raise
        except Exception as err:  # truncated chunks surface as ReaderError, struct.error, zstd errors...
            where = f"after topic {last[0]} at stamp {last[1]}" if last else "before the first message"
            raise BagError(f"{self.path}: bag is truncated or malformed {where}: {err!r}") from err

    def _typestore_for(self, typename: str, topic: str):
        store = typestore()
        if typename in store.types:
            return store
        # A type outside the Jazzy store: register it from the definition the bag carries,
        # in a store of this reader's own so the shared one stays pristine.
        if self._store is None:
            from rosbags.typesys import Stores, get_typestore

            self._store = get_typestore(Stores.ROS2_JAZZY)
        if typename not in self._store.types:
            from rosbags.typesys import get_types_from_idl, get_types_from_msg

            info = self._require_open().topics[topic]
            try:
                text = info.msgdef.data
                types = get_types_from_idl(text) if text.startswith("=" * 80 + "\nIDL: ") else \
                    get_types_from_msg(text, typename)
                self._store.register(types)
            except Exception as err:
                raise MessageError(f"unknown message type {typename!r} and its definition does not parse: {err!r}",
                                   topic=topic) from err
        return self._store

    def deserialize(self, topic: str, typename: str, stamp: int, data: bytes):
        """One CDR message as a rosbags message object; MessageError names topic and stamp on failure."""
        store = self._typestore_for(typename, topic)
        try:
            return store.deserialize_cdr(data, typename)
        except Exception as err:  # rosbags raises assorted errors on malformed CDR
            raise MessageError(f"cannot deserialise {typename}: {err!r}", topic=topic, stamp=stamp) from err

    def messages(self, topics: Iterable[str] | None = None) -> Iterator[tuple[str, int, object]]:
        """``(topic, log_time_ns, msg)`` decoded, in log-time order."""
        for topic, typename, stamp, data in self.raw_messages(topics):
            yield topic, stamp, self.deserialize(topic, typename, stamp, data)
