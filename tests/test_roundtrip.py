"""Every writer followed by the reader gives back the same captures (within the encoding's quantisation)."""

from __future__ import annotations

import numpy as np
import pytest

from graspctl.io.bag_source import BagSource
from graspctl.io.bag_writer import BagWriteOptions, write_mcap, write_rosbag1, write_rosbag2
from graspctl.io.folder import FolderSource, write_folder
from graspctl.io.sources import open_captures

HALF_MM = 0.0005 + 1e-6


def _check_same(original, restored, depth_tol: float, color_exact: bool = True):
    assert len(restored) == len(original)
    for a, b in zip(original, restored, strict=True):
        assert b.stamp_ns == a.stamp_ns
        assert b.intrinsics.same_as(a.intrinsics)
        if color_exact:
            assert np.array_equal(b.color, a.color)
        else:
            assert np.abs(b.color.astype(int) - a.color.astype(int)).mean() < 4  # JPEG at quality 95
        assert np.array_equal(np.isnan(b.depth), np.isnan(a.depth))
        valid = ~np.isnan(a.depth)
        assert np.abs(b.depth[valid] - a.depth[valid]).max() <= depth_tol
        if a.T_world_camera is None:
            assert b.T_world_camera is None
        else:
            assert np.allclose(b.T_world_camera, a.T_world_camera, atol=1e-9)


@pytest.mark.parametrize(("depth_format", "tol"), [("png", HALF_MM), ("npy", 0.0)])
def test_folder_round_trip(tmp_path, captures, depth_format, tol):
    captures[1].metallic_mask = captures[1].depth < 0.6
    write_folder(tmp_path / "cap", captures, depth_format=depth_format)
    restored = list(FolderSource(tmp_path / "cap").captures())
    _check_same(captures, restored, tol)
    assert [c.id for c in restored] == [c.id for c in captures]
    assert np.array_equal(restored[1].metallic_mask, captures[1].metallic_mask)


BAG_CASES = [
    ("rgb8", "32FC1", 0.0, True),
    ("bgr8", "16UC1", HALF_MM, True),
    ("png", "compressedDepth", HALF_MM, True),
    ("jpeg", "32FC1", 0.0, False),
]


@pytest.mark.parametrize(("color", "depth", "tol", "exact"), BAG_CASES)
@pytest.mark.parametrize("container", ["rosbag1", "rosbag2-mcap", "rosbag2-sqlite3", "mcap"])
def test_bag_round_trip(tmp_path, captures, container, color, depth, tol, exact):
    options = BagWriteOptions(color_format=color, depth_format=depth)
    if container == "rosbag1":
        path = tmp_path / "out.bag"
        write_rosbag1(path, captures, options)
    elif container == "mcap":
        path = tmp_path / "out.mcap"
        write_mcap(path, captures, options)
    else:
        path = tmp_path / "out"
        write_rosbag2(path, captures, options, storage=container.split("-")[1])
    source = open_captures(path)
    assert isinstance(source, BagSource)
    restored = list(source.captures())
    assert source.pairing.paired == 3 and source.pairing.unpaired_color == 0
    _check_same(captures, restored, tol, color_exact=exact)
    source.close()


def test_compressed_depth_32fc1_round_trip_keeps_sub_millimetre_precision(captures):
    from graspctl.io.image_codec import decode_compressed, encode_compressed_depth

    depth = captures[0].depth
    fmt, payload = encode_compressed_depth(depth, "32FC1")
    decoded, encoding = decode_compressed(fmt, np.frombuffer(payload, np.uint8))
    valid = ~np.isnan(depth)
    assert encoding == "32FC1"
    assert np.array_equal(np.isnan(decoded), ~valid)
    # inverse-depth quantisation: one step is depth^2 / A, 0.04 mm at 0.8 m
    assert np.abs(decoded[valid] - depth[valid]).max() < 1e-4


def test_world_pose_from_a_tf_chain(tmp_path, captures):
    """A bag whose camera pose is given as world -> base (static) -> camera (per frame) composes the chain."""
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    from graspctl.core.transforms import invert, make_transform
    from graspctl.io import rosmsg
    from graspctl.io.bag_writer import capture_messages

    typestore = get_typestore(Stores.ROS2_HUMBLE)
    factory = rosmsg.MessageFactory(typestore)
    T_world_base = make_transform(np.eye(3), [1.0, 2.0, 0.5])
    options = BagWriteOptions()
    path = tmp_path / "chain"
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        conns = {t: writer.add_connection(t, m, typestore=typestore) for t, m in options.topics.items()}
        static = writer.add_connection("/tf_static", rosmsg.TF_MESSAGE, typestore=typestore)
        msg = factory.tf_message([("world", "base", 0, T_world_base)])
        writer.write(static, 0, typestore.serialize_cdr(msg, rosmsg.TF_MESSAGE))
        for capture in captures:
            capture.T_world_camera = T_world_base @ capture.T_world_camera
        for topic, msgtype, stamp, message in capture_messages(captures, factory, options):
            if msgtype == rosmsg.TF_MESSAGE:
                index = (stamp - captures[0].stamp_ns) // 33_333_333
                T_base_camera = invert(T_world_base) @ captures[index].T_world_camera
                message = factory.tf_message([("base", options.camera_frame, stamp, T_base_camera)])
            writer.write(conns[topic], stamp, typestore.serialize_cdr(message, msgtype))
    restored = list(BagSource(path).captures())
    for a, b in zip(captures, restored, strict=True):
        assert np.allclose(b.T_world_camera, a.T_world_camera, atol=1e-9)


@pytest.mark.parametrize("container", ["rosbag1", "rosbag2", "mcap"])
def test_real_lidar_clouds_round_trip(tmp_path, container):
    """The real Luminar clouds (padding, uint16/uint32 fields) survive every writer unchanged."""
    from tests.conftest import shared_data

    with BagSource(shared_data("bags", "test.bag")) as bag:
        clouds = list(bag.point_clouds())
    path = {"rosbag1": tmp_path / "c.bag", "rosbag2": tmp_path / "c", "mcap": tmp_path / "c.mcap"}[container]
    writer = {"rosbag1": write_rosbag1, "rosbag2": write_rosbag2, "mcap": write_mcap}[container]
    writer(path, [], clouds={"/luminar_pointcloud": clouds})
    with BagSource(path) as back:
        assert [(t.name, t.count) for t in back.topics] == [("/luminar_pointcloud", 5)]
        restored = list(back.point_clouds())
    for a, b in zip(clouds, restored, strict=True):
        assert np.array_equal(a.points, b.points)
        assert (b.frame_id, b.stamp_ns) == (a.frame_id, a.stamp_ns)
        assert set(b.fields) == set(a.fields)
        for name, values in a.fields.items():
            assert b.fields[name].dtype == values.dtype and np.array_equal(b.fields[name], values)


def test_cache_entries_read_back_and_damaged_ones_read_as_none(tmp_path):
    """A cache entry reads back as written; a missing entry, a damaged one, one lacking a named array
    and one holding a pickled object read as None; a cache folder that cannot be written raises
    nothing."""
    from graspctl.io.cache import read_entry, write_entry

    entry = tmp_path / "cache" / "models" / "a.npz"
    arrays = {"points": np.arange(12.0).reshape(4, 3), "counts": np.array([1, 3])}
    write_entry(entry, arrays)
    read = read_entry(entry, ["points", "counts"])
    assert read is not None and all(np.array_equal(read[k], v) for k, v in arrays.items())
    assert read_entry(tmp_path / "none.npz", ["points"]) is None
    assert read_entry(entry, ["points", "normals"]) is None
    entry.write_bytes(b"PK\x03\x04 not a zip")
    assert read_entry(entry, ["points"]) is None
    with open(entry, "wb") as handle:
        np.savez(handle, points=np.array([{"code": "x"}], dtype=object))
    assert read_entry(entry, ["points"]) is None  # object arrays need pickles, which are refused
    blocked = tmp_path / "file"
    blocked.write_text("a file where the cache folder would be")
    write_entry(blocked / "models" / "b.npz", arrays)
    assert blocked.is_file()
