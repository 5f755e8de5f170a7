"""Reading rosbag2 bags (mcap or sqlite3, compressed or not) with the pinned Jazzy type store."""

from __future__ import annotations

from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import NamedTuple

from ..errors import BagError, MessageError
from .convert import typestore


# rosbag2 stores a type's IDL definition with those of the types it uses, each section headed
# by this separator and an "IDL: pkg/msg/Type" line (the header is not IDL).
IDL_SEPARATOR = "=" * 80 + "\n"


def types_from_definition(text: str, typename: str, *, idl: bool = False) -> dict:
    """The types a bag's message definition declares, ready for ``Typestore.register``.

    ``text`` is ros2msg (``typename``'s fields, then its dependencies after separator lines) or
    ros2idl: rosbag2's concatenation of headed IDL sections, or, with ``idl``, bare IDL.
    """
    from rosbags.typesys import get_types_from_idl, get_types_from_msg

    if text.startswith(IDL_SEPARATOR + "IDL: "):
        types = {}
        for section in text.split(IDL_SEPARATOR)[1:]:
            _header, _, body = section.partition("\n")
            types.update(get_types_from_idl(body))
        return types
    return get_types_from_idl(text) if idl else get_types_from_msg(text, typename)


class TopicInfo(NamedTuple):
    typename: str
    count: int


def _normalise(name: str) -> str:
    return name.lstrip("/")


class BagReader:
    """A rosbag2 reader; use it as a context manager.

    ``path`` is a bag folder (with metadata.yaml) or a single .mcap / .db3 file (a .db3 file
    beside its bag's metadata.yaml reads as that bag: only the metadata says whether its
    messages are compressed, and how). Storage errors
    (a truncated or malformed file) raise BagError naming the last message read; a message that
    does not deserialise raises MessageError naming its topic and log time.

    ``recover=True`` reads what survives of an mcap file whose end is missing (a recorder that
    was killed): every complete chunk, in time order chunk by chunk; ``recovered`` then says
    what was wrong (it is None for a sound bag).
    """

    def __init__(self, path, *, recover: bool = False):
        self.path = Path(path)
        self.recover = recover
        self.recovered: str | None = None
        self._reader = None
        self._salvage = None
        self._store = None

    def open(self) -> BagReader:
        from rosbags.rosbag2 import Reader

        if not self.path.exists():
            raise BagError(f"{self.path}: no such bag")
        path = self.path
        if path.suffix == ".db3" and path.is_file() and (path.parent / "metadata.yaml").is_file():
            path = path.parent
        try:
            reader = Reader(path)
            reader.open()
        except Exception as err:  # the storage plugins raise assorted errors on corrupt files
            salvage = self._scan()
            if self.recover and salvage is not None and salvage.count:
                self._salvage = salvage
                self.recovered = f"{err}; {salvage.error or 'the file ends early'}"
                return self
            raise BagError(f"{self.path}: cannot open bag (malformed or truncated?): {err}"
                           f"{self._describe(salvage)}") from err
        self._reader = reader
        return self

    def _scan(self):
        """A forward scan of a broken single-file mcap bag (None for anything else)."""
        from .salvage import Salvage

        files = [self.path] if self.path.suffix == ".mcap" else sorted(self.path.glob("*.mcap"))
        if len(files) != 1 or not files[0].is_file():
            return None
        return Salvage.scan(files[0])

    @staticmethod
    def _describe(salvage) -> str:
        """Where a broken mcap file stops making sense: its last complete message, if any."""
        if salvage is None:
            return ""
        if not salvage.count:
            return "; no complete message in it"
        topic, stamp = salvage.last
        return (f"; {salvage.count} messages readable, the last on topic {topic} at stamp {stamp}; "
                f"BagReader(recover=True) reads them")

    def close(self) -> None:
        self._salvage = None
        if self._reader is not None:
            reader, self._reader = self._reader, None
            reader.close()

    def __enter__(self) -> BagReader:
        return self.open()

    def __exit__(self, exc_type, exc, tb) -> None:
        self.close()

    def _require_open(self):
        if self._reader is None and self._salvage is None:
            raise BagError(f"{self.path}: bag is not open (use BagReader as a context manager)")
        return self._reader

    @property
    def topics(self) -> dict[str, TopicInfo]:
        """Every topic with its message type and count."""
        reader = self._require_open()
        if reader is None:
            return {name: TopicInfo(t.typename, t.count) for name, t in self._salvage.topics.items()}
        return {name: TopicInfo(info.msgtype or "", int(info.msgcount)) for name, info in reader.topics.items()}

    @property
    def start_ns(self) -> int:
        if not self.message_count:
            return 0
        reader = self._require_open()
        return self._salvage.start_ns if reader is None else int(reader.start_time)

    @property
    def end_ns(self) -> int:
        """The log time of the last message (rosbags' end_time is one past it)."""
        if not self.message_count:
            return 0
        reader = self._require_open()
        return self._salvage.end_ns if reader is None else max(int(reader.end_time) - 1, self.start_ns)

    @property
    def duration_ns(self) -> int:
        return self.end_ns - self.start_ns

    @property
    def message_count(self) -> int:
        reader = self._require_open()
        return self._salvage.count if reader is None else int(reader.message_count)

    def transient_local(self, topic: str) -> bool:
        """Whether ``topic`` was offered transient local (latched) when it was recorded.

        A player should publish such a topic transient local too: a transient-local subscriber
        hears nothing from a volatile publisher.
        """
        from rosbags.interfaces import QosDurability

        reader = self._require_open()
        if reader is None:
            return False  # a salvaged mcap keeps no QoS worth trusting
        name = self.find(topic)
        return any(q.durability == QosDurability.TRANSIENT_LOCAL
                   for c in reader.connections if c.topic == name
                   for q in getattr(c.ext, "offered_qos_profiles", ()))

    def find(self, name: str) -> str | None:
        """The bag's spelling of topic ``name`` (with or without a leading slash), or None."""
        for topic in self.topics:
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
        if self._require_open() is None:
            yield from self._salvage.messages(None if topics is None else {self.find(t) for t in topics} - {None})
            return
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
            from rosbags.interfaces import MessageDefinitionFormat

            reader = self._require_open()
            try:
                if reader is None:
                    text, idl = self._salvage.topics[topic].msgdef, False
                else:
                    msgdef = reader.topics[topic].msgdef
                    text, idl = msgdef.data, msgdef.format == MessageDefinitionFormat.IDL
                self._store.register(types_from_definition(text, typename, idl=idl))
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
