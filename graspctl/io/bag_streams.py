"""Message streams over the three container kinds, behind one interface.

ROS 1 bags and ROS 2 bag folders go through `rosbags.highlevel.AnyReader`; bare MCAP files through the
`mcap` reader with rosbags' deserializers, because AnyReader needs a bag folder's metadata.yaml.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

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
    msg: object


class RosbagsStream:
    """ROS 1 `.bag` files and ROS 2 bag folders (sqlite3 or mcap storage)."""

    def __init__(self, path: Path) -> None:
        from rosbags.highlevel import AnyReader
        from rosbags.typesys import Stores, get_typestore

        self.path = path
        try:
            self._reader = AnyReader([path], default_typestore=get_typestore(Stores.ROS2_HUMBLE))
            self._reader.open()
        except Exception as err:  # rosbags raises several unrelated types for damaged files
            raise InputError(path, f"not a readable bag ({_first_line(err)})") from None
        self.format = "rosbag1" if path.suffix == ".bag" else f"rosbag2 ({self._storage()})"

    def _storage(self) -> str:
        return "mcap" if any(self.path.glob("*.mcap")) else "sqlite3"

    @property
    def topics(self) -> list[TopicInfo]:
        counts: dict[tuple[str, str], int] = {}
        for conn in self._reader.connections:
            key = (conn.topic, conn.msgtype)
            counts[key] = counts.get(key, 0) + conn.msgcount
        return [TopicInfo(t, m, c) for (t, m), c in sorted(counts.items())]

    def messages(self, topics: set[str]) -> Iterator[Message]:
        connections = [c for c in self._reader.connections if c.topic in topics]
        if not connections:
            return
        try:
            for conn, log_time, raw in self._reader.messages(connections=connections):
                yield Message(conn.topic, conn.msgtype, log_time, self._reader.deserialize(raw, conn.msgtype))
        except Exception as err:
            raise InputError(self.path, f"damaged bag: {_first_line(err)}") from None

    def close(self) -> None:
        self._reader.close()


class McapStream:
    """Bare `.mcap` files with ROS 2 (cdr) or ROS 1 message encoding."""

    def __init__(self, path: Path) -> None:
        from mcap.reader import make_reader
        from rosbags.typesys import Stores, get_typestore

        self.path = path
        self.format = "mcap"
        self._file = path.open("rb")
        self._typestore = get_typestore(Stores.ROS2_HUMBLE)
        try:
            self._reader = make_reader(self._file)
            self._summary = self._reader.get_summary()
            if self._summary is None:
                raise ValueError("no summary section (file truncated or not finished)")
        except Exception as err:
            self._file.close()
            raise InputError(path, f"not a readable MCAP file ({_first_line(err)})") from None
        self._registered: set[str] = set()

    @property
    def topics(self) -> list[TopicInfo]:
        counts = self._summary.statistics.channel_message_counts if self._summary.statistics else {}
        out = []
        for channel_id, channel in self._summary.channels.items():
            schema = self._summary.schemas.get(channel.schema_id)
            msgtype = _normalise_msgtype(schema.name) if schema else ""
            out.append(TopicInfo(channel.topic, msgtype, int(counts.get(channel_id, 0))))
        return sorted(out, key=lambda t: t.name)

    def messages(self, topics: set[str]) -> Iterator[Message]:
        if not topics:
            return
        try:
            for schema, channel, message in self._reader.iter_messages(topics=sorted(topics)):
                msgtype = _normalise_msgtype(schema.name)
                self._register(schema, msgtype)
                if channel.message_encoding == "ros1":
                    msg = self._typestore.deserialize_ros1(message.data, msgtype)
                else:
                    msg = self._typestore.deserialize_cdr(message.data, msgtype)
                yield Message(channel.topic, msgtype, message.log_time, msg)
        except InputError:
            raise
        except Exception as err:
            raise InputError(self.path, f"damaged MCAP file: {_first_line(err)}") from None

    def _register(self, schema, msgtype: str) -> None:
        if msgtype in self._registered:
            return
        from rosbags.typesys import get_types_from_msg

        if schema.encoding in ("ros2msg", "ros1msg") and schema.data:
            types = get_types_from_msg(schema.data.decode(), msgtype)
            self._typestore.register({k: v for k, v in types.items() if k not in self._typestore.fielddefs})
        elif msgtype not in self._typestore.fielddefs:
            raise InputError(
                self.path, f"schema {schema.name!r} has encoding {schema.encoding!r}, not a ROS one"
            )
        self._registered.add(msgtype)

    def close(self) -> None:
        self._file.close()


def _normalise_msgtype(name: str) -> str:
    """'sensor_msgs/Image' (ROS 1 spelling) and 'sensor_msgs/msg/Image' both to the latter."""
    parts = name.split("/")
    return f"{parts[0]}/msg/{parts[1]}" if len(parts) == 2 else name


def _first_line(err: BaseException) -> str:
    text = str(err).strip() or type(err).__name__
    return text.splitlines()[0]
