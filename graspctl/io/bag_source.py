"""Captures from ROS 1 bags, ROS 2 bags and bare MCAP files.

Topics are chosen by message type and name unless given: colour = an Image/CompressedImage topic without
"depth" in its name (preferring "color"/"rgb"), depth = one with "depth" in its name or a depth encoding,
camera info = the CameraInfo topic that shares the longest prefix with the colour topic. Colour and depth
are paired by header stamp (see `pairing`); `T_world_camera` comes from /tf and /tf_static when a chain
joins the colour frame to the world frame (by default the root of the colour frame's tree).
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from graspctl.core.camera import CameraIntrinsics
from graspctl.core.capture import Capture
from graspctl.core.pointcloud import PointCloud
from graspctl.errors import CaptureFailure, InputError
from graspctl.io import rosmsg
from graspctl.io.bag_streams import Damaged, McapStream, Message, RosbagsStream, TopicInfo
from graspctl.io.image_codec import CodecError
from graspctl.io.organized_cloud import capture_from_cloud
from graspctl.io.pairing import PairingStats, Stamped, pair_by_stamp
from graspctl.io.tf_tree import TfTree

TF_TOPICS = ("/tf", "/tf_static")
TF_TYPES = (rosmsg.TF_MESSAGE, "tf/msg/tfMessage")


@dataclass(frozen=True)
class BagOptions:
    color_topic: str | None = None
    depth_topic: str | None = None
    info_topic: str | None = None
    tolerance_s: float = 0.02
    world_frame: str | None = None


@dataclass(frozen=True)
class TopicChoice:
    color: str
    depth: str
    info: str | None


class BagSource:
    def __init__(self, path: Path, options: BagOptions | None = None) -> None:
        self.path = Path(path)
        self.options = options or BagOptions()
        self._stream = _open_stream(self.path)
        self.format = self._stream.format
        self.pairing = PairingStats()
        self._info_damage = ""  # why CameraInfo or tf messages could not be read, when some could not

    @property
    def topics(self) -> list[TopicInfo]:
        return self._stream.topics

    def close(self) -> None:
        self._stream.close()

    def __enter__(self) -> BagSource:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # --- topic choice ------------------------------------------------------------------------------

    def image_topics(self) -> list[str]:
        """The image topics (Image or CompressedImage) that hold messages."""
        return [t.name for t in self.topics if t.msgtype in rosmsg.IMAGE_TYPES and t.count > 0]

    def organised_cloud_topic(self) -> str | None:
        """The first PointCloud2 topic whose first readable message is organised (height > 1)."""
        for topic in sorted(t.name for t in self.topics if t.msgtype == rosmsg.POINT_CLOUD2 and t.count > 0):
            first = next((m for m in self._stream.messages({topic}) if isinstance(m, Message)), None)
            if first is not None and int(first.msg.height) > 1:
                return topic
        return None

    def _cloud_captures(self, topic: str, skip_failures: bool) -> Iterator[Capture | CaptureFailure]:
        """A capture per organised cloud of `topic`, in log order; world poses from /tf as for images."""
        _, tf = self._read_info_and_tf(None)
        for index, message in enumerate(self._stream.messages({topic})):
            try:
                if isinstance(message, Damaged):
                    where = f"{message.topic} at {_seconds(message.log_time_ns)}"
                    raise InputError(self.path, f"capture {index}: {where}: {message.reason}")
                try:
                    cloud = rosmsg.pointcloud2_to_cloud(message.msg)
                except ValueError as err:
                    raise InputError(self.path, f"capture {index}: {topic}: {err}") from None
                stamp = cloud.stamp_ns or message.log_time_ns
                capture = capture_from_cloud(cloud, f"{index:06d}", stamp, index, self.path)
                capture.T_world_camera = self._world_pose(tf, cloud.frame_id, stamp)
            except InputError as err:
                if not skip_failures:
                    raise
                yield CaptureFailure(f"{index:06d}", err)
                continue
            yield capture

    def choose_topics(self) -> TopicChoice:
        topics = {t.name: t for t in self.topics}
        given = self.options
        for name in (given.color_topic, given.depth_topic, given.info_topic):
            if name is not None and name not in topics:
                raise InputError(self.path, f"topic {name} is not in the bag")
        images = self.image_topics()
        if not images:
            raise InputError(self.path, "no image topic (sensor_msgs/Image or CompressedImage)")
        depth = given.depth_topic or self._pick_depth(images)
        if depth is None:
            raise InputError(self.path, "no depth image topic; name one with --depth-topic")
        colors = [t for t in images if t != depth and "depth" not in t.lower()]
        color = given.color_topic or _prefer(colors, ("color", "rgb", "image_raw"))
        if color is None:
            raise InputError(self.path, "no colour image topic; name one with --color-topic")
        infos = [t.name for t in self.topics if t.msgtype == rosmsg.CAMERA_INFO]
        info = given.info_topic or max(infos, key=lambda t: _shared_segments(t, color), default=None)
        return TopicChoice(color, depth, info)

    def _pick_depth(self, images: list[str]) -> str | None:
        named = [t for t in images if "depth" in t.lower()]
        if named:
            return _prefer(named, ("aligned", "registered", "image_rect", "image_raw"))
        for topic in images:
            first = next((m for m in self._stream.messages({topic}) if isinstance(m, Message)), None)
            if first is not None and rosmsg.image_encoding(first.msg, first.msgtype) in (
                "16UC1",
                "mono16",
                "32FC1",
            ):
                return topic
        return None

    # --- captures ----------------------------------------------------------------------------------

    def captures(self, skip_failures: bool = False) -> Iterator[Capture | CaptureFailure]:
        """Paired captures in stamp order; `self.pairing` holds the counts once iteration ends.

        With `skip_failures` a pair that does not decode, or whose colour or depth message is damaged,
        comes out as a `CaptureFailure` in its place; a damaged message that pairs with nothing as one
        named by its log time; and damage that ends the stream as a last one. A bag without image
        topics whose PointCloud2 topic is organised (a depth camera's points, one per pixel) gives a
        capture per cloud (`organized_cloud.capture_from_cloud`).
        """
        if not self.image_topics() and (cloud_topic := self.organised_cloud_topic()) is not None:
            yield from self._cloud_captures(cloud_topic, skip_failures)
            return
        choice = self.choose_topics()
        infos, tf = self._read_info_and_tf(choice.info)
        if not infos:
            if damage := self._info_damage or self._stream.damage:
                raise InputError(self.path, f"no readable CameraInfo for {choice.color}: {damage}")
            raise InputError(self.path, f"no CameraInfo for {choice.color}; name one with --info-topic")
        usable = [(stamp, info) for stamp, info in infos if not isinstance(info, str)]
        if not usable:  # a damaged or bad CameraInfo is passed over while another one can stand in
            raise InputError(self.path, f"no usable CameraInfo on {choice.info}: {infos[0][1]}")
        self.pairing = PairingStats()
        tolerance_ns = round(self.options.tolerance_s * 1e9)
        lost: list[Stamped[Message | Damaged]] = []
        pairs = pair_by_stamp(self._image_events(choice), tolerance_ns, self.pairing, on_unpaired=lost.append)
        index = 0
        try:
            for index, (color, depth) in enumerate(pairs):
                try:
                    yield self._capture(index, color, depth, usable, tf)
                except InputError as err:
                    if not skip_failures:
                        raise
                    yield CaptureFailure(f"{index:06d}", err)
                yield from self._unpaired_damage(lost, skip_failures)
            yield from self._unpaired_damage(lost, skip_failures)
        except InputError as err:  # the container itself is damaged past this point
            if not skip_failures:
                raise
            yield CaptureFailure(f"{index + 1:06d}", err)

    def _unpaired_damage(
        self, lost: list[Stamped[Message | Damaged]], skip_failures: bool
    ) -> Iterator[CaptureFailure]:
        """A failure for each damaged frame that paired with nothing: its capture is lost unnumbered."""
        for frame in lost:
            if isinstance(frame.item, Damaged):
                where = f"{frame.item.topic} at" if frame.item.topic else "at"
                err = InputError(self.path, f"{where} {_seconds(frame.stamp_ns)}: {frame.item.reason}")
                if not skip_failures:
                    raise err
                yield CaptureFailure(f"damaged@{_seconds(frame.stamp_ns)}", err)
        lost.clear()

    def _image_events(self, choice: TopicChoice) -> Iterator[tuple[str, Stamped[Message | Damaged]]]:
        for message in self._stream.messages({choice.color, choice.depth}):
            if isinstance(message, Damaged):
                stamp = message.log_time_ns
            else:
                stamp = rosmsg.stamp_ns(message.msg.header) or message.log_time_ns
            kind = "depth" if message.topic == choice.depth else "color"
            yield kind, Stamped(stamp, message)

    def _read_info_and_tf(
        self, info_topic: str | None
    ) -> tuple[list[tuple[int, CameraIntrinsics | str]], TfTree]:
        """CameraInfo by stamp (a string saying what is wrong in place of a bad or damaged one) and the
        tf tree."""
        tf_topics = {t.name for t in self.topics if t.msgtype in TF_TYPES and t.name in TF_TOPICS}
        wanted = tf_topics | ({info_topic} if info_topic else set())
        infos: list[tuple[int, CameraIntrinsics | str]] = []
        tree = TfTree()
        self._info_damage = ""
        for message in self._stream.messages(wanted):
            if isinstance(message, Damaged):
                self._info_damage = self._info_damage or message.reason
                if message.topic == info_topic:
                    infos.append((message.log_time_ns, f"damaged CameraInfo: {message.reason}"))
                continue  # a damaged transform leaves a gap that lookups interpolate across or refuse
            if message.topic == info_topic:
                stamp = rosmsg.stamp_ns(message.msg.header) or message.log_time_ns
                try:
                    infos.append((stamp, rosmsg.camera_info_to_intrinsics(message.msg)))
                except ValueError as err:
                    infos.append((stamp, f"bad CameraInfo on {info_topic}: {err}"))
            else:
                for parent, child, stamp, matrix in rosmsg.tf_edges(message.msg):
                    tree.add(parent, child, stamp, matrix, static=message.topic == "/tf_static")
        infos.sort(key=lambda item: item[0])
        return infos, tree

    def _capture(
        self,
        index: int,
        color: Stamped[Message | Damaged],
        depth: Stamped[Message | Damaged],
        infos: list[tuple[int, CameraIntrinsics]],
        tf: TfTree,
    ) -> Capture:
        color_message, depth_message = self._readable(index, color), self._readable(index, depth)
        try:
            color_image = rosmsg.decode_image(color_message.msg, color_message.msgtype)
            depth_image = rosmsg.decode_image(depth_message.msg, depth_message.msgtype)
        except CodecError as err:
            raise InputError(self.path, f"capture {index}: {err}") from None
        if not depth_image.is_depth:
            raise InputError(
                self.path, f"{depth_message.topic} has encoding {depth_image.encoding}, not a depth one"
            )
        if color_image.is_depth:
            raise InputError(
                self.path, f"{color_message.topic} has encoding {color_image.encoding}, not a colour one"
            )
        rgb, metres = color_image.as_rgb(), depth_image.as_depth()
        if rgb.shape[:2] != metres.shape:
            raise InputError(
                self.path,
                f"colour/depth size mismatch: {rgb.shape[1]}x{rgb.shape[0]} colour, "
                f"{metres.shape[1]}x{metres.shape[0]} depth",
            )
        intrinsics = _latest_before(infos, color.stamp_ns)
        if (intrinsics.height, intrinsics.width) != metres.shape:
            raise InputError(
                self.path,
                f"CameraInfo is {intrinsics.width}x{intrinsics.height}, images are "
                f"{metres.shape[1]}x{metres.shape[0]}",
            )
        return Capture(
            id=f"{index:06d}",
            stamp_ns=color.stamp_ns,
            color=rgb,
            depth=metres,
            intrinsics=intrinsics,
            T_world_camera=self._world_pose(tf, color_image.frame_id, color.stamp_ns),
            source_path=str(self.path),
            source_index=index,
        )

    def _readable(self, index: int, frame: Stamped[Message | Damaged]) -> Message:
        """The frame's message, or the InputError that names capture `index` when it is damaged."""
        if isinstance(frame.item, Damaged):
            where = f"{frame.item.topic} at {_seconds(frame.stamp_ns)}"
            raise InputError(self.path, f"capture {index}: {where}: {frame.item.reason}")
        return frame.item

    def _world_pose(self, tf: TfTree, camera_frame: str, stamp_ns: int) -> np.ndarray | None:
        camera_frame = camera_frame.lstrip("/")
        if not tf or not tf.knows(camera_frame):
            return None
        world = self.options.world_frame or tf.root_of(camera_frame)
        if world == camera_frame:
            return None
        return tf.lookup(world, camera_frame, stamp_ns)

    # --- point clouds ------------------------------------------------------------------------------

    def point_clouds(self, topic: str | None = None) -> Iterator[PointCloud]:
        names = [t.name for t in self.topics if t.msgtype == rosmsg.POINT_CLOUD2]
        if topic is not None and topic not in names:
            raise InputError(self.path, f"{topic} is not a PointCloud2 topic of the bag")
        if not names:
            raise InputError(self.path, "no sensor_msgs/PointCloud2 topic")
        for message in self._stream.messages({topic} if topic else set(names)):
            if isinstance(message, Damaged):
                continue
            try:
                yield rosmsg.pointcloud2_to_cloud(message.msg)
            except ValueError as err:
                raise InputError(self.path, f"{message.topic}: {err}") from None


def _open_stream(path: Path) -> McapStream | RosbagsStream:
    """The message stream of a container: MCAP files (bare or as a ROS 2 bag's storage) through our
    chunk-by-chunk reader, ROS 1 bags and sqlite3 ROS 2 bags through rosbags."""
    if path.suffix == ".mcap":
        return McapStream(path)
    if path.is_dir() and (files := sorted(path.glob("*.mcap"))):
        return McapStream(path, files, format="rosbag2 (mcap)")
    return RosbagsStream(path)


def _prefer(candidates: list[str], words: tuple[str, ...]) -> str | None:
    for word in words:
        for name in candidates:
            if word in name.lower():
                return name
    return candidates[0] if candidates else None


def _shared_segments(a: str, b: str) -> int:
    """How many leading name segments two topics share (/camera/color/x and /camera/color/y: 2)."""
    count = 0
    for x, y in zip(a.strip("/").split("/"), b.strip("/").split("/"), strict=False):
        if x != y:
            break
        count += 1
    return count


def _seconds(stamp_ns: int) -> str:
    return f"{stamp_ns // 1_000_000_000}.{stamp_ns % 1_000_000_000:09d}"


def _latest_before(infos: list[tuple[int, CameraIntrinsics]], stamp_ns: int) -> CameraIntrinsics:
    chosen = infos[0][1]
    for stamp, intrinsics in infos:
        if stamp > stamp_ns:
            break
        chosen = intrinsics
    return chosen
