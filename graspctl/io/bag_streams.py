"""Message streams over the three container kinds, behind one interface.

Every stream yields `Message`s in log-time order and, where part of the container is damaged, a
`Damaged` record in place of each message it cannot read, so that one bad chunk or row costs the
captures it held and no others:

- ROS 1 bags: rosbags' reader for the index and connections; chunks are read one at a time, so a chunk
  that does not decompress marks its own messages damaged (the format has no checksums: a bit flip that
  still decompresses goes unseen).
- ROS 2 bags with sqlite3 storage: rosbags for the connections and types, rows read one at a time, so a
  damaged page costs the rows on it.
- MCAP files, bare or as ROS 2 bag storage: chunks read one at a time with their CRCs checked; a chunk
  that fails its CRC marks the messages its message index lists damaged.
"""

from __future__ import annotations

import io
import sqlite3
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from graspctl.errors import InputError


@dataclass(frozen=True)
class TopicInfo:
    name: str
    msgtype: str
    count: int


@dataclass(frozen=True)
class Message:
    topic: str
    msgtype: str
    log_time_ns: int
    msg: Any  # a rosbags message object of `msgtype`


@dataclass(frozen=True)
class Damaged:
    """A message of `topic` logged at `log_time_ns` that the container holds but cannot give back."""

    topic: str
    log_time_ns: int
    reason: str


class RosbagsStream:
    """ROS 1 `.bag` files and ROS 2 bag folders with sqlite3 storage."""

    def __init__(self, path: Path) -> None:
        from rosbags.highlevel import AnyReader
        from rosbags.typesys import Stores, get_typestore

        self.path = path
        try:
            self._reader = AnyReader([path], default_typestore=get_typestore(Stores.ROS2_HUMBLE))
            self._reader.open()
        except Exception as err:  # rosbags raises several unrelated types for damaged files
            raise InputError(path, f"not a readable bag ({_first_line(err)})") from None
        self.format = "rosbag1" if path.suffix == ".bag" else "rosbag2 (sqlite3)"

    @property
    def topics(self) -> list[TopicInfo]:
        counts: dict[tuple[str, str], int] = {}
        for conn in self._reader.connections:
            key = (conn.topic, conn.msgtype)
            counts[key] = counts.get(key, 0) + conn.msgcount
        return [TopicInfo(t, m, c) for (t, m), c in sorted(counts.items())]

    def messages(self, topics: set[str]) -> Iterator[Message | Damaged]:
        connections = [c for c in self._reader.connections if c.topic in topics]
        if not connections:
            return
        raw_messages = _ros1_raw(connections) if self.path.suffix == ".bag" else self._sqlite_raw(connections)
        for item in raw_messages:
            if isinstance(item, Damaged):
                yield item
                continue
            conn, log_time, raw = item
            try:
                msg = self._reader.deserialize(raw, conn.msgtype)
            except Exception as err:
                yield Damaged(conn.topic, log_time, f"message does not deserialize ({_first_line(err)})")
                continue
            yield Message(conn.topic, conn.msgtype, log_time, msg)

    damage = ""  # rosbags reads the index whole at open: a bag it opens has none to report

    def _sqlite_raw(self, connections: list[Any]) -> Iterator[tuple[Any, int, bytes] | Damaged]:
        """(connection, log time, raw bytes) of each row, or `Damaged` for a row that cannot be read."""
        by_topic = {c.topic: c for c in connections}
        for database in sorted(self.path.glob("*.db3")):
            try:
                db = sqlite3.connect(f"file:{database}?mode=ro&immutable=1", uri=True)
            except sqlite3.Error as err:
                raise InputError(database, f"not a readable sqlite3 file ({err})") from None
            try:
                try:
                    names = dict(db.execute("SELECT id, name FROM topics").fetchall())
                    ids = [i for i, name in names.items() if name in by_topic]
                    marks = ",".join("?" * len(ids))
                    rows = db.execute(
                        f"SELECT id, topic_id, timestamp FROM messages WHERE topic_id IN ({marks}) "
                        "ORDER BY timestamp, id",
                        ids,
                    ).fetchall()
                except sqlite3.Error as err:
                    raise InputError(
                        database, f"damaged bag: its message table cannot be listed ({err})"
                    ) from None
                for row_id, topic_id, stamp in rows:
                    conn = by_topic[names[topic_id]]
                    try:
                        (data,) = db.execute("SELECT data FROM messages WHERE id = ?", (row_id,)).fetchone()
                    except sqlite3.Error as err:
                        yield Damaged(
                            conn.topic, stamp, f"row {row_id} of {database.name} is damaged ({err})"
                        )
                        continue
                    yield conn, stamp, data
            finally:
                db.close()

    def close(self) -> None:
        self._reader.close()


def _ros1_raw(connections: list[Any]) -> Iterator[tuple[Any, int, bytes] | Damaged]:
    """(connection, log time, raw bytes) in log-time order from a ROS 1 bag, chunk by chunk.

    rosbags' own `messages()` stops at the first chunk that does not decompress; this walks the same
    index (`indexes`: connection id -> (time, chunk position, offset)) and marks each message of such a
    chunk damaged instead.
    """
    from rosbags.rosbag1.reader import Header, RecordType, read_bytes, read_uint32

    entries = sorted((entry, conn) for conn in connections for entry in conn.owner.indexes[conn.id])
    chunk_pos, chunk, chunk_error = None, io.BytesIO(), ""
    for entry, conn in entries:
        reader = conn.owner
        if entry.chunk_pos != chunk_pos:
            chunk_pos, chunk_error = entry.chunk_pos, ""
            header = reader.chunks[chunk_pos]
            try:
                reader.bio.seek(header.datapos)
                chunk = io.BytesIO(header.decompressor(read_bytes(reader.bio, header.datasize)))
            except Exception as err:
                chunk_error = f"chunk at byte {chunk_pos} is damaged ({_first_line(err)})"
        if chunk_error:
            yield Damaged(conn.topic, entry.time, chunk_error)
            continue
        try:
            chunk.seek(entry.offset)
            record = Header.read(chunk)
            while record.get_uint8("op") == RecordType.CONNECTION:
                chunk.seek(read_uint32(chunk), io.SEEK_CUR)
                record = Header.read(chunk)
            if record.get_uint8("op") != RecordType.MSGDATA:
                raise ValueError("the index points at no message")
            data = read_bytes(chunk, read_uint32(chunk))
        except Exception as err:
            yield Damaged(
                conn.topic,
                entry.time,
                f"message in chunk at byte {chunk_pos} is damaged ({_first_line(err)})",
            )
            continue
        yield conn, entry.time, data


class McapStream:
    """MCAP files with ROS 2 (cdr) or ROS 1 message encoding: bare `.mcap` files and the storage
    files of ROS 2 bag folders."""

    def __init__(self, path: Path, files: list[Path] | None = None, format: str = "mcap") -> None:
        from rosbags.typesys import Stores, get_typestore

        self.path = path
        self.format = format
        self._typestore = get_typestore(Stores.ROS2_HUMBLE)
        self._files = [_McapFile(f) for f in (files or [path])]
        self._registered: set[str] = set()

    @property
    def topics(self) -> list[TopicInfo]:
        counts: dict[tuple[str, str], int] = {}
        for file in self._files:
            for name, msgtype, count in file.topics():
                counts[name, msgtype] = counts.get((name, msgtype), 0) + count
        return [TopicInfo(t, m, c) for (t, m), c in sorted(counts.items())]

    def messages(self, topics: set[str]) -> Iterator[Message | Damaged]:
        if not topics:
            return
        for file in self._files:
            for item in file.records(topics):
                if isinstance(item, Damaged):
                    yield item
                    continue
                schema, channel, message = item
                if schema is None:
                    raise InputError(file.path, f"channel {channel.topic} has no schema")
                msgtype = _normalise_msgtype(schema.name)
                self._register(schema, msgtype)
                try:
                    if channel.message_encoding == "ros1":
                        msg = self._typestore.deserialize_ros1(message.data, msgtype)
                    else:
                        msg = self._typestore.deserialize_cdr(message.data, msgtype)
                except Exception as err:
                    reason = f"message does not deserialize ({_first_line(err)})"
                    yield Damaged(channel.topic, message.log_time, reason)
                    continue
                yield Message(channel.topic, msgtype, message.log_time, msg)

    @property
    def damage(self) -> str:
        """Why part of the container could not be read, found while opening it ("" when nothing)."""
        return next((f"{file.path.name}: {file.damage}" for file in self._files if file.damage), "")

    def _register(self, schema: Any, msgtype: str) -> None:
        if msgtype in self._registered:
            return
        from rosbags.typesys import get_types_from_msg

        if schema.encoding in ("ros2msg", "ros1msg") and schema.data:
            try:
                types = get_types_from_msg(schema.data.decode(), msgtype)
                self._typestore.register(
                    {k: v for k, v in types.items() if k not in self._typestore.fielddefs}
                )
            except Exception as err:
                raise InputError(
                    self.path, f"schema {schema.name!r} does not parse ({_first_line(err)})"
                ) from None
        elif msgtype not in self._typestore.fielddefs:
            raise InputError(
                self.path, f"schema {schema.name!r} has encoding {schema.encoding!r}, not a ROS one"
            )
        self._registered.add(msgtype)

    def close(self) -> None:
        for file in self._files:
            file.close()


MCAP_RECORD_LIMIT = 512 << 20  # bytes; a damaged length field above this is damage, not a record to allocate


class _McapFile:
    """One MCAP file, read chunk by chunk through its summary's chunk indexes with CRCs checked; a file
    without a readable summary (a recording cut off, a damaged index) is read front to back instead, up
    to where it ends or breaks."""

    def __init__(self, path: Path) -> None:
        from mcap.reader import SeekingReader

        self.path = path
        self._file = path.open("rb")
        self._summary = None
        self._linear_topics: list[tuple[str, str, int]] | None = None
        self.damage = ""  # what a front-to-back read found broken, when the file has no summary
        try:
            self._summary = SeekingReader(self._file, record_size_limit=MCAP_RECORD_LIMIT).get_summary()
        except Exception:
            self._summary = None
        if self._summary is None:
            try:
                self._linear_topics = self._scan()
            except InputError:
                self._file.close()
                raise

    def topics(self) -> list[tuple[str, str, int]]:
        if self._linear_topics is not None:
            return self._linear_topics
        summary = self._summary
        assert summary is not None  # a file without one was scanned front to back at opening
        counts = summary.statistics.channel_message_counts if summary.statistics else {}
        out = []
        for channel_id, channel in summary.channels.items():
            schema = summary.schemas.get(channel.schema_id)
            msgtype = _normalise_msgtype(schema.name) if schema else ""
            out.append((channel.topic, msgtype, int(counts.get(channel_id, 0))))
        return out

    def records(self, topics: set[str]) -> Iterator[tuple[Any, Any, Any] | Damaged]:
        """(schema, channel, message) in log-time order within each chunk, chunks in time order."""
        if self._summary is None:
            yield from self._linear(topics)
            return
        from mcap.data_stream import ReadDataStream
        from mcap.reader import SeekingReader
        from mcap.records import Chunk, MessageIndex
        from mcap.records import Message as McapMessage
        from mcap.stream_reader import breakup_chunk

        summary = self._summary
        wanted = {i: c for i, c in summary.channels.items() if c.topic in topics}
        if not summary.chunk_indexes:  # an unchunked file: read straight through, no CRCs to check
            self._file.seek(0)
            yield from SeekingReader(self._file, record_size_limit=MCAP_RECORD_LIMIT).iter_messages(
                topics=sorted(topics)
            )
            return
        chunks = sorted(summary.chunk_indexes, key=lambda c: (c.message_start_time, c.chunk_start_offset))
        for index in chunks:
            if not wanted.keys() & index.message_index_offsets.keys():
                continue
            try:
                if index.chunk_length > MCAP_RECORD_LIMIT:
                    raise ValueError(f"its index says it is {index.chunk_length} bytes long")
                self._file.seek(index.chunk_start_offset + 1 + 8)
                chunk = Chunk.read(ReadDataStream(self._file))
                records = breakup_chunk(chunk, validate_crc=True)
            except Exception as err:
                reason = f"chunk at byte {index.chunk_start_offset} is damaged ({_first_line(err)})"
                for channel_id, offset in index.message_index_offsets.items():
                    if channel_id not in wanted:
                        continue
                    try:
                        self._file.seek(offset + 1 + 8)
                        times = [t for t, _ in MessageIndex.read(ReadDataStream(self._file)).records]
                    except Exception:
                        times = [index.message_start_time]
                    for stamp in times:
                        yield Damaged(wanted[channel_id].topic, stamp, reason)
                continue
            messages = [r for r in records if isinstance(r, McapMessage) and r.channel_id in wanted]
            for message in sorted(messages, key=lambda m: m.log_time):
                channel = wanted[message.channel_id]
                yield summary.schemas.get(channel.schema_id), channel, message

    def _linear(self, topics: set[str] | None) -> Iterator[tuple[Any, Any, Any] | Damaged]:
        """Every record front to back (what a cut-off recording still holds), then a `Damaged` for
        the point where the file ends or breaks, when it does before its footer."""
        from mcap.records import Channel, Chunk, MessageIndex, Schema
        from mcap.records import Message as McapMessage
        from mcap.stream_reader import StreamReader, breakup_chunk

        schemas: dict[int, Any] = {}
        channels: dict[int, Any] = {}
        last_time = 0
        damaged: tuple[int, str, bool] | None = None  # a damaged chunk: start time, reason, named yet
        self._file.seek(0)
        reader = StreamReader(self._file, emit_chunks=True, record_size_limit=MCAP_RECORD_LIMIT)
        try:
            for record in reader.records:
                inner = [record]
                if isinstance(record, MessageIndex) and damaged is not None:
                    channel = channels.get(record.channel_id)  # the index after a chunk lists its messages
                    if channel is not None and (topics is None or channel.topic in topics):
                        for stamp, _ in record.records:
                            yield Damaged(channel.topic, stamp, damaged[1])
                    damaged = (damaged[0], damaged[1], True)
                    continue
                if damaged is not None and not damaged[2]:
                    yield Damaged("", damaged[0], damaged[1])
                damaged = None
                if isinstance(record, Chunk):
                    try:
                        inner = breakup_chunk(record, validate_crc=True)
                    except Exception as err:
                        last_time = record.message_end_time
                        damaged = (
                            record.message_start_time,
                            f"a chunk is damaged ({_first_line(err)})",
                            False,
                        )
                        continue
                for item in inner:
                    if isinstance(item, Schema):
                        schemas[item.id] = item
                    elif isinstance(item, Channel):
                        channels[item.id] = item
                    elif isinstance(item, McapMessage) and item.channel_id in channels:
                        channel = channels[item.channel_id]
                        last_time = max(last_time, item.log_time)
                        if topics is None or channel.topic in topics:
                            yield schemas.get(channel.schema_id), channel, item
        except Exception as err:
            reason = (
                f"the file ends or breaks at byte {self._file.tell()} ({_first_line(err)}); the rest is lost"
            )
            yield Damaged("", last_time + 1, reason)

    def _scan(self) -> list[tuple[str, str, int]]:
        """Topic, type and message count of a file read front to back."""
        counts: dict[tuple[str, str], int] = {}
        for item in self._linear(None):
            if isinstance(item, Damaged):
                self.damage = self.damage or item.reason
                continue
            schema, channel, _ = item
            key = (channel.topic, _normalise_msgtype(schema.name) if schema else "")
            counts[key] = counts.get(key, 0) + 1
        if not counts:
            raise InputError(self.path, "not a readable MCAP file (no message could be read)")
        return [(t, m, c) for (t, m), c in counts.items()]

    def close(self) -> None:
        self._file.close()


def _normalise_msgtype(name: str) -> str:
    """'sensor_msgs/Image' (ROS 1 spelling) and 'sensor_msgs/msg/Image' both to the latter."""
    parts = name.split("/")
    return f"{parts[0]}/msg/{parts[1]}" if len(parts) == 2 else name


def _first_line(err: BaseException) -> str:
    text = str(err).strip() or type(err).__name__
    return text.splitlines()[0]
