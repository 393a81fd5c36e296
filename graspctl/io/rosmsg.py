"""Deserialized ROS messages (rosbags objects, ROS 1 or ROS 2 flavour) to and from the model's arrays."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

import numpy as np

from graspctl.core.camera import CameraIntrinsics
from graspctl.core.pointcloud import PointCloud, pack_rgb, unpack_rgb
from graspctl.core.transforms import transform_from_pose
from graspctl.io import image_codec

IMAGE = "sensor_msgs/msg/Image"
COMPRESSED_IMAGE = "sensor_msgs/msg/CompressedImage"
CAMERA_INFO = "sensor_msgs/msg/CameraInfo"
POINT_CLOUD2 = "sensor_msgs/msg/PointCloud2"
TF_MESSAGE = "tf2_msgs/msg/TFMessage"
IMAGE_TYPES = (IMAGE, COMPRESSED_IMAGE)

# sensor_msgs/PointField datatype codes
_POINT_FIELD_DTYPES = {1: "i1", 2: "u1", 3: "i2", 4: "u2", 5: "i4", 6: "u4", 7: "f4", 8: "f8"}


@dataclass
class DecodedImage:
    """An image message decoded to an array; `encoding` says whether it is colour or depth."""

    array: np.ndarray
    encoding: str
    stamp_ns: int
    frame_id: str

    @property
    def is_depth(self) -> bool:
        return self.encoding in image_codec.DEPTH_ENCODINGS

    def as_rgb(self) -> np.ndarray:
        return image_codec.to_rgb(self.array, self.encoding)

    def as_depth(self) -> np.ndarray:
        return image_codec.depth_from_encoding(self.array, self.encoding)


def stamp_ns(header: Any) -> int:
    return int(header.stamp.sec) * 1_000_000_000 + int(header.stamp.nanosec)


def decode_image(msg: Any, msgtype: str) -> DecodedImage:
    """Image or CompressedImage to an array; raises image_codec.CodecError when unsupported."""
    if msgtype == IMAGE:
        array = image_codec.decode_raw(
            msg.encoding, msg.height, msg.width, msg.step, msg.data, bool(msg.is_bigendian)
        )
        encoding = msg.encoding
    else:
        array, encoding = image_codec.decode_compressed(msg.format, msg.data)
    return DecodedImage(array, encoding, stamp_ns(msg.header), msg.header.frame_id)


def image_encoding(msg: Any, msgtype: str) -> str:
    """The encoding a message declares, without decoding the pixels (used to tell depth topics)."""
    if msgtype == IMAGE:
        return msg.encoding
    parts = [p.strip() for p in msg.format.split(";")]
    if len(parts) > 1 and parts[1].startswith("compressedDepth"):
        return "32FC1" if parts[0] == "32FC1" else "16UC1"
    return parts[0] if parts[0] in image_codec.DEPTH_ENCODINGS else "rgb8"


def camera_info_to_intrinsics(msg: Any) -> CameraIntrinsics:
    k = _field(msg, "k")
    d = _field(msg, "d")
    return CameraIntrinsics(int(msg.width), int(msg.height), np.asarray(k, dtype=float).reshape(3, 3), d)


def pointcloud2_to_cloud(msg: Any) -> PointCloud:
    """PointCloud2 to points, with the dtype built from `fields` and `offsets` (padding is skipped).

    Packed `rgb`/`rgba` (float32 or uint32 holding 0x00RRGGBB) becomes colours; every other non-xyz field
    is kept under its name.
    """
    endian = ">" if msg.is_bigendian else "<"
    names, formats, offsets = [], [], []
    for f in msg.fields:
        code = _POINT_FIELD_DTYPES.get(int(f.datatype))
        if code is None:
            raise ValueError(f"PointField {f.name!r} has unknown datatype {f.datatype}")
        names.append(f.name)
        formats.append(np.dtype(endian + code) if int(f.count) <= 1 else (endian + code, int(f.count)))
        offsets.append(int(f.offset))
    dtype = np.dtype(
        {"names": names, "formats": formats, "offsets": offsets, "itemsize": int(msg.point_step)}
    )
    count = int(msg.width) * int(msg.height)
    raw = np.frombuffer(memoryview(msg.data), dtype=np.uint8)
    if int(msg.row_step) * int(msg.height) > raw.size or int(msg.point_step) * int(msg.width) > int(
        msg.row_step
    ):
        raise ValueError(f"PointCloud2 data holds {raw.size} bytes, its header describes more")
    rows = raw[: int(msg.row_step) * int(msg.height)].reshape(int(msg.height), int(msg.row_step))
    packed = np.ascontiguousarray(rows[:, : int(msg.point_step) * int(msg.width)]).reshape(-1)
    records = packed.view(dtype)[:count]
    if not {"x", "y", "z"} <= set(names):
        raise ValueError("PointCloud2 has no x, y, z fields")
    points = np.stack([records[c].astype(np.float32) for c in "xyz"], axis=1)
    colors = None
    extra = {}
    for name in names:
        if name in "xyz":
            continue
        if name in ("rgb", "rgba"):
            colors = unpack_rgb(records[name])
        else:
            extra[name] = np.ascontiguousarray(records[name])
    grid = (int(msg.width), int(msg.height)) if int(msg.height) > 1 else None
    return PointCloud(
        points,
        colors=colors,
        fields=extra,
        frame_id=msg.header.frame_id,
        stamp_ns=stamp_ns(msg.header),
        grid=grid,
    )


def tf_edges(msg: Any) -> list[tuple[str, str, int, np.ndarray]]:
    """TFMessage to (parent, child, stamp_ns, T_parent_child) tuples."""
    edges = []
    for tr in msg.transforms:
        t, q = tr.transform.translation, tr.transform.rotation
        matrix = transform_from_pose(np.array([t.x, t.y, t.z]), np.array([q.x, q.y, q.z, q.w]))
        edges.append(
            (tr.header.frame_id.lstrip("/"), tr.child_frame_id.lstrip("/"), stamp_ns(tr.header), matrix)
        )
    return edges


def _field(msg: Any, name: str) -> Any:
    """CameraInfo fields are lower case in ROS 2 (k, d) and upper case in ROS 1 (K, D)."""
    return getattr(msg, name) if hasattr(msg, name) else getattr(msg, name.upper())


# --- building messages for the writers --------------------------------------------------------------


class MessageFactory:
    """Builds message objects of one typestore (ROS 1 or ROS 2 field spellings hidden from callers)."""

    def __init__(self, typestore: Any) -> None:
        self.typestore = typestore

    def make(self, typename: str, **values: Any) -> Any:
        cls = self.typestore.types[typename]
        names = {f.name.lower(): f.name for f in dataclasses.fields(cls) if f.name != "__msgtype__"}
        kwargs = {names[key.lower()]: value for key, value in values.items()}
        if "seq" in names and "seq" not in kwargs:
            kwargs["seq"] = 0
        return cls(**kwargs)

    def header(self, stamp: int, frame_id: str) -> Any:
        time = self.make(
            "builtin_interfaces/msg/Time", sec=stamp // 1_000_000_000, nanosec=stamp % 1_000_000_000
        )
        return self.make("std_msgs/msg/Header", stamp=time, frame_id=frame_id)

    def image(self, array: np.ndarray, encoding: str, stamp: int, frame_id: str) -> Any:
        height, width = array.shape[:2]
        data = np.ascontiguousarray(array).view(np.uint8).reshape(-1)
        return self.make(
            IMAGE,
            header=self.header(stamp, frame_id),
            height=height,
            width=width,
            encoding=encoding,
            is_bigendian=0,
            step=data.size // height,
            data=data,
        )

    def compressed_image(self, fmt: str, payload: bytes, stamp: int, frame_id: str) -> Any:
        return self.make(
            COMPRESSED_IMAGE,
            header=self.header(stamp, frame_id),
            format=fmt,
            data=np.frombuffer(payload, dtype=np.uint8),
        )

    def camera_info(self, intrinsics: CameraIntrinsics, stamp: int, frame_id: str) -> Any:
        K = intrinsics.K
        projection = np.zeros((3, 4))
        projection[:, :3] = K
        roi = self.make(
            "sensor_msgs/msg/RegionOfInterest", x_offset=0, y_offset=0, height=0, width=0, do_rectify=False
        )
        return self.make(
            CAMERA_INFO,
            header=self.header(stamp, frame_id),
            height=intrinsics.height,
            width=intrinsics.width,
            distortion_model="plumb_bob",
            d=np.asarray(intrinsics.distortion, dtype=np.float64),
            k=K.reshape(-1).astype(np.float64),
            r=np.eye(3).reshape(-1),
            p=projection.reshape(-1),
            binning_x=0,
            binning_y=0,
            roi=roi,
        )

    def tf_message(self, edges: list[tuple[str, str, int, np.ndarray]]) -> Any:
        from scipy.spatial.transform import Rotation

        transforms = []
        for parent, child, stamp, matrix in edges:
            q = Rotation.from_matrix(matrix[:3, :3]).as_quat()
            t = matrix[:3, 3]
            transforms.append(
                self.make(
                    "geometry_msgs/msg/TransformStamped",
                    header=self.header(stamp, parent),
                    child_frame_id=child,
                    transform=self.make(
                        "geometry_msgs/msg/Transform",
                        translation=self.make("geometry_msgs/msg/Vector3", x=t[0], y=t[1], z=t[2]),
                        rotation=self.make("geometry_msgs/msg/Quaternion", x=q[0], y=q[1], z=q[2], w=q[3]),
                    ),
                )
            )
        return self.make(TF_MESSAGE, transforms=transforms)

    def pointcloud2(self, cloud: PointCloud, stamp: int, frame_id: str) -> Any:
        """x y z float32, packed rgb when the cloud has colours, then every extra field with its own type;
        an organised cloud keeps its grid as height x width."""
        width, height = cloud.grid if cloud.grid is not None else (len(cloud), 1)
        layout: list[tuple[str, str | np.dtype]] = [("x", "<f4"), ("y", "<f4"), ("z", "<f4")]
        if cloud.colors is not None:
            layout.append(("rgb", "<f4"))
        layout += [(name, values.dtype.newbyteorder("<")) for name, values in cloud.fields.items()]
        records = np.zeros(len(cloud), dtype=layout)
        for i, c in enumerate("xyz"):
            records[c] = cloud.points[:, i]
        if cloud.colors is not None:
            records["rgb"] = pack_rgb(cloud.colors)
        for name, values in cloud.fields.items():
            records[name] = values
        codes = {np.dtype(v).str[1:]: k for k, v in _POINT_FIELD_DTYPES.items()}
        offsets = {name: spec[1] for name, spec in (records.dtype.fields or {}).items()}
        fields = [
            self.make(
                "sensor_msgs/msg/PointField",
                name=name,
                offset=offsets[name],
                datatype=codes[records.dtype[name].str[1:]],
                count=1,
            )
            for name in offsets
        ]
        return self.make(
            POINT_CLOUD2,
            header=self.header(stamp, frame_id),
            height=height,
            width=width,
            fields=fields,
            is_bigendian=False,
            point_step=records.dtype.itemsize,
            row_step=records.dtype.itemsize * width,
            data=records.view(np.uint8).reshape(-1),
            is_dense=True,
        )
