"""Writers for ROS 1 bags, ROS 2 bags (mcap or sqlite3 storage) and bare MCAP files.

Each capture becomes a colour image, a depth image, a CameraInfo and, when the capture has a world pose,
a /tf transform world -> camera frame, all stamped with the capture's stamp, so that `BagSource` reads
the same captures back.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from graspctl.core.capture import Capture
from graspctl.core.pointcloud import PointCloud
from graspctl.io import image_codec, rosmsg
from graspctl.io.atomic import atomic_path

COLOR_FORMATS = ("rgb8", "bgr8", "jpeg", "png")
DEPTH_FORMATS = ("32FC1", "16UC1", "compressedDepth")


@dataclass(frozen=True)
class BagWriteOptions:
    """`depth_format` 32FC1 is lossless; 16UC1 and compressedDepth keep whole millimetres. A chunk of
    a ROS 1 bag or bare MCAP file is closed once it holds `chunk_bytes`."""

    color_format: str = "rgb8"
    depth_format: str = "32FC1"
    color_topic: str = "/camera/color/image_raw"
    depth_topic: str = "/camera/aligned_depth_to_color/image_raw"
    info_topic: str = "/camera/color/camera_info"
    camera_frame: str = "camera_color_optical_frame"
    world_frame: str = "world"
    chunk_bytes: int = 1 << 20

    def __post_init__(self) -> None:
        if self.color_format not in COLOR_FORMATS:
            raise ValueError(f"colour format must be one of {', '.join(COLOR_FORMATS)}")
        if self.depth_format not in DEPTH_FORMATS:
            raise ValueError(f"depth format must be one of {', '.join(DEPTH_FORMATS)}")

    @property
    def compressed_color(self) -> bool:
        return self.color_format in ("jpeg", "png")

    @property
    def topics(self) -> dict[str, str]:
        """Topic name -> message type, with image_transport's suffixes for compressed streams."""
        color = self.color_topic + ("/compressed" if self.compressed_color else "")
        depth = self.depth_topic + ("/compressedDepth" if self.depth_format == "compressedDepth" else "")
        return {
            color: rosmsg.COMPRESSED_IMAGE if self.compressed_color else rosmsg.IMAGE,
            depth: rosmsg.COMPRESSED_IMAGE if self.depth_format == "compressedDepth" else rosmsg.IMAGE,
            self.info_topic: rosmsg.CAMERA_INFO,
            "/tf": rosmsg.TF_MESSAGE,
        }


def capture_messages(
    captures: Iterable[Capture], factory: rosmsg.MessageFactory, options: BagWriteOptions
) -> Iterator[tuple[str, str, int, object]]:
    """(topic, msgtype, stamp, message) for every capture, colour first."""
    color_topic, depth_topic, info_topic, tf_topic = options.topics
    frame = options.camera_frame
    for capture in captures:
        stamp = capture.stamp_ns
        if options.compressed_color:
            fmt, payload = image_codec.encode_compressed_color(capture.color, options.color_format)
            yield (
                color_topic,
                rosmsg.COMPRESSED_IMAGE,
                stamp,
                factory.compressed_image(fmt, payload, stamp, frame),
            )
        else:
            pixels = capture.color if options.color_format == "rgb8" else capture.color[:, :, ::-1]
            yield color_topic, rosmsg.IMAGE, stamp, factory.image(pixels, options.color_format, stamp, frame)
        if options.depth_format == "compressedDepth":
            fmt, payload = image_codec.encode_compressed_depth(capture.depth, "16UC1")
            yield (
                depth_topic,
                rosmsg.COMPRESSED_IMAGE,
                stamp,
                factory.compressed_image(fmt, payload, stamp, frame),
            )
        elif options.depth_format == "16UC1":
            pixels = image_codec.depth_to_millimetres(capture.depth)
            yield depth_topic, rosmsg.IMAGE, stamp, factory.image(pixels, "16UC1", stamp, frame)
        else:
            pixels = image_codec.depth_to_float(capture.depth)
            yield depth_topic, rosmsg.IMAGE, stamp, factory.image(pixels, "32FC1", stamp, frame)
        yield info_topic, rosmsg.CAMERA_INFO, stamp, factory.camera_info(capture.intrinsics, stamp, frame)
        if capture.T_world_camera is not None:
            edge = (options.world_frame, frame, stamp, np.asarray(capture.T_world_camera))
            yield tf_topic, rosmsg.TF_MESSAGE, stamp, factory.tf_message([edge])


def cloud_messages(
    clouds: Mapping[str, Iterable[PointCloud]], factory: rosmsg.MessageFactory
) -> Iterator[tuple[str, str, int, object]]:
    """(topic, msgtype, stamp, message) for point clouds, keyed by the topic they go to."""
    for topic, stream in clouds.items():
        for cloud in stream:
            message = factory.pointcloud2(cloud, cloud.stamp_ns, cloud.frame_id)
            yield topic, rosmsg.POINT_CLOUD2, cloud.stamp_ns, message


class _Connections:
    """Registers a topic with the writer on its first message, so no empty topics are written."""

    def __init__(self, register: Callable[[str, str], Any]) -> None:
        self._register = register
        self._known: dict[str, Any] = {}

    def __getitem__(self, topic_and_type: tuple[str, str]) -> Any:
        topic, msgtype = topic_and_type
        if topic not in self._known:
            self._known[topic] = self._register(topic, msgtype)
        return self._known[topic]


def _messages(
    captures: Iterable[Capture],
    clouds: Mapping[str, Iterable[PointCloud]] | None,
    factory: rosmsg.MessageFactory,
    options: BagWriteOptions,
) -> Iterator[tuple[str, str, int, object]]:
    yield from capture_messages(captures, factory, options)
    yield from cloud_messages(clouds or {}, factory)


def write_rosbag1(
    path: str | Path,
    captures: Iterable[Capture],
    options: BagWriteOptions | None = None,
    clouds: Mapping[str, Iterable[PointCloud]] | None = None,
) -> None:
    """A ROS 1 bag with lz4-compressed chunks."""
    from rosbags.rosbag1 import Writer

    options = options or BagWriteOptions()
    typestore = _ros1_typestore()
    factory = rosmsg.MessageFactory(typestore)
    with atomic_path(path) as tmp:
        writer = Writer(tmp)
        writer.set_compression(Writer.CompressionFormat.LZ4)
        writer.chunk_threshold = options.chunk_bytes
        with writer:
            connections = _Connections(lambda t, m: writer.add_connection(t, m, typestore=typestore))
            for topic, msgtype, stamp, msg in _messages(captures, clouds, factory, options):
                writer.write(connections[topic, msgtype], stamp, typestore.serialize_ros1(msg, msgtype))


def _ros1_typestore() -> Any:
    """Noetic's standard types plus tf2_msgs/TFMessage, which rosbags' Noetic store does not ship."""
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    typestore = get_typestore(Stores.ROS1_NOETIC)
    typestore.register(get_types_from_msg("geometry_msgs/TransformStamped[] transforms", rosmsg.TF_MESSAGE))
    return typestore


def write_rosbag2(
    path: str | Path,
    captures: Iterable[Capture],
    options: BagWriteOptions | None = None,
    storage: str = "mcap",
    clouds: Mapping[str, Iterable[PointCloud]] | None = None,
) -> None:
    """A ROS 2 bag folder (metadata.yaml + one storage file), mcap storage by default."""
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    options = options or BagWriteOptions()
    plugin = {"mcap": StoragePlugin.MCAP, "sqlite3": StoragePlugin.SQLITE3}[storage]
    typestore = get_typestore(Stores.ROS2_HUMBLE)
    factory = rosmsg.MessageFactory(typestore)
    with (
        atomic_path(path) as tmp,
        Writer(tmp, version=Writer.VERSION_LATEST, storage_plugin=plugin) as writer,
    ):
        connections = _Connections(lambda t, m: writer.add_connection(t, m, typestore=typestore))
        for topic, msgtype, stamp, msg in _messages(captures, clouds, factory, options):
            writer.write(connections[topic, msgtype], stamp, typestore.serialize_cdr(msg, msgtype))


def write_mcap(
    path: str | Path,
    captures: Iterable[Capture],
    options: BagWriteOptions | None = None,
    clouds: Mapping[str, Iterable[PointCloud]] | None = None,
) -> None:
    """A bare MCAP file with the ros2 profile: cdr messages and ros2msg schemas."""
    from mcap.writer import CompressionType, Writer
    from rosbags.typesys import Stores, get_typestore

    options = options or BagWriteOptions()
    typestore = get_typestore(Stores.ROS2_HUMBLE)
    factory = rosmsg.MessageFactory(typestore)
    with atomic_path(path) as tmp, tmp.open("wb") as stream:
        writer = Writer(stream, compression=CompressionType.LZ4, chunk_size=options.chunk_bytes)
        writer.start(profile="ros2", library="graspctl")

        def register(topic: str, msgtype: str) -> int:
            msgdef, _ = typestore.generate_msgdef(msgtype, ros_version=2)
            schema = writer.register_schema(name=msgtype, encoding="ros2msg", data=msgdef.encode())
            return writer.register_channel(topic=topic, message_encoding="cdr", schema_id=schema)

        connections = _Connections(register)
        for topic, msgtype, stamp, msg in _messages(captures, clouds, factory, options):
            data = bytes(typestore.serialize_cdr(msg, msgtype))
            writer.add_message(connections[topic, msgtype], log_time=stamp, data=data, publish_time=stamp)
        writer.finish()
