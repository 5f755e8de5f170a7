"""Reading what survives of an mcap file whose end is missing (a recording that was killed).

rosbags needs the mcap summary at the end of the file; a recorder that dies never writes it.
Every chunk written before that is intact, though, and a plain forward scan recovers them.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path


@dataclass
class SalvagedTopic:
    typename: str
    msgdef: str
    count: int = 0


@dataclass
class Salvage:
    """The complete messages at the start of a broken mcap file, found by a forward scan.

    ``error`` says where and why the scan stopped (None when the file is whole).
    """

    path: Path
    topics: dict[str, SalvagedTopic] = field(default_factory=dict)
    start_ns: int = 0
    end_ns: int = 0
    count: int = 0
    last: tuple[str, int] | None = None  # topic and log time of the last complete message
    error: str | None = None

    @classmethod
    def scan(cls, path) -> Salvage:
        out = cls(Path(path))
        first = last = None
        for topic, _typename, stamp, _data in out._records(count=True):
            first = stamp if first is None else min(first, stamp)
            last = stamp if last is None else max(last, stamp)
        out.start_ns, out.end_ns = first or 0, last or 0
        return out

    def _records(self, *, count: bool = False, wanted: set[str] | None = None
                 ) -> Iterator[tuple[str, str, int, bytes]]:
        from mcap.records import Channel, Chunk, Message, Schema
        from mcap.stream_reader import StreamReader, breakup_chunk

        schemas, channels, last = {}, {}, None
        with self.path.open("rb") as stream:
            records = StreamReader(stream, skip_magic=False).records
            while True:
                try:
                    record = next(records)
                    batch = breakup_chunk(record, validate_crc=True) if isinstance(record, Chunk) else [record]
                except StopIteration:
                    return
                except Exception as err:  # the first broken record ends what can be trusted
                    if count:
                        where = f"after topic {last[0]} at stamp {last[1]}" if last else "before the first message"
                        self.error = f"broken {where}: {err!r}"
                    return
                messages = []
                for rec in batch:
                    if isinstance(rec, Schema):
                        schemas[rec.id] = rec
                    elif isinstance(rec, Channel):
                        schema = schemas.get(rec.schema_id)
                        typename = schema.name if schema is not None else ""
                        channels[rec.id] = (rec.topic, typename)
                        if count and rec.topic not in self.topics:
                            self.topics[rec.topic] = SalvagedTopic(
                                typename, schema.data.decode() if schema is not None else "")
                    elif isinstance(rec, Message) and rec.channel_id in channels:
                        topic, typename = channels[rec.channel_id]
                        messages.append((rec.log_time, topic, typename, rec.data))
                # Within a chunk, messages are in write order: sort them, as the index would.
                for stamp, topic, typename, data in sorted(messages, key=lambda m: m[0]):
                    last = (topic, stamp)
                    if count:
                        self.topics[topic].count += 1
                        self.count += 1
                        self.last = last
                    if wanted is None or topic in wanted:
                        yield topic, typename, stamp, data

    def messages(self, wanted: set[str] | None = None) -> Iterator[tuple[str, str, int, bytes]]:
        """``(topic, typename, log_time_ns, cdr_bytes)`` of the complete chunks, chunk by chunk."""
        yield from self._records(wanted=wanted)
