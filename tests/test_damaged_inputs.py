"""Damaged recordings: one bad chunk, row or message costs the captures it held, and is named; every
intact capture still comes out equal to the one an undamaged copy gives."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from graspctl.core.camera import CameraIntrinsics
from graspctl.errors import CaptureFailure
from graspctl.io import rosmsg
from graspctl.io.bag_writer import BagWriteOptions, write_mcap, write_rosbag1, write_rosbag2
from graspctl.io.sources import open_captures
from tests.conftest import shared_data, synthetic_capture
from tests.test_cli import run

SMALL = CameraIntrinsics.from_focal(160, 120, 154.0, 154.0, 80.0, 60.0)
SMALL_CHUNKS = BagWriteOptions(chunk_bytes=60_000)  # about one capture a chunk at 160x120


@pytest.fixture
def small_captures():
    rng = np.random.default_rng(7)
    return [synthetic_capture(i, rng, SMALL) for i in range(6)]


def _flip(path: Path, offset: int, count: int = 64) -> None:
    data = bytearray(path.read_bytes())
    for i in range(offset, offset + count):
        data[i] ^= 0x5A
    path.write_bytes(bytes(data))


def _read_all(path: Path) -> tuple[dict, list[CaptureFailure]]:
    source = open_captures(path)
    try:
        items = list(source.captures(skip_failures=True))
    finally:
        source.close()
    return {c.id: c for c in items if not isinstance(c, CaptureFailure)}, [
        c for c in items if isinstance(c, CaptureFailure)
    ]


def _assert_intact_equal(damaged: dict, reference: dict) -> None:
    for capture_id, capture in damaged.items():
        ref = reference[capture_id]
        assert np.array_equal(capture.color, ref.color), capture_id
        assert np.array_equal(capture.depth, ref.depth, equal_nan=True), capture_id


def _ros1_chunk_offsets(path: Path) -> list[int]:
    """Where each chunk's compressed data begins, read with rosbags' own reader."""
    from rosbags.rosbag1 import Reader

    with Reader(path) as reader:
        return [reader.chunks[info.pos].datapos for info in reader.chunk_infos]


def test_a_ros1_chunk_that_does_not_decompress_costs_its_captures_only(tmp_path, small_captures):
    intact = tmp_path / "intact.bag"
    write_rosbag1(intact, small_captures, SMALL_CHUNKS)
    damaged = tmp_path / "damaged.bag"
    shutil.copy(intact, damaged)
    offsets = _ros1_chunk_offsets(intact)
    assert len(offsets) >= 5
    _flip(damaged, offsets[3], 8)  # the LZ4 frame header of the fourth chunk
    reference, _ = _read_all(intact)
    good, failures = _read_all(damaged)
    assert len(reference) == 6
    assert 1 <= len(failures) <= 2 and len(good) + len(failures) == 6
    assert all("chunk at byte" in f.error.problem and "damaged" in f.error.problem for f in failures)
    assert {f.capture_id for f in failures}.isdisjoint(good)
    _assert_intact_equal(good, reference)


def test_an_mcap_chunk_with_a_wrong_crc_is_named_not_read_as_depth(tmp_path, small_captures):
    from mcap.reader import make_reader

    intact = tmp_path / "intact.mcap"
    write_mcap(intact, small_captures, SMALL_CHUNKS)
    with intact.open("rb") as stream:
        chunks = sorted(make_reader(stream).get_summary().chunk_indexes, key=lambda c: c.chunk_start_offset)
    damaged = tmp_path / "damaged.mcap"
    shutil.copy(intact, damaged)
    middle = chunks[3]
    _flip(damaged, middle.chunk_start_offset + middle.chunk_length // 2)  # payload bytes, not the header
    reference, _ = _read_all(intact)
    good, failures = _read_all(damaged)
    assert 1 <= len(failures) <= 2 and len(good) + len(failures) == 6
    assert all("crc validation failed" in f.error.problem for f in failures)
    _assert_intact_equal(good, reference)


def test_a_damaged_sqlite_row_names_its_own_capture_and_the_run_exits_1(tmp_path, small_captures):
    intact = tmp_path / "intact"
    write_rosbag2(intact, small_captures, SMALL_CHUNKS, storage="sqlite3")
    damaged = tmp_path / "damaged"
    shutil.copytree(intact, damaged)
    database = next(damaged.glob("*.db3"))
    _flip(database, database.stat().st_size // 2)
    reference, _ = _read_all(intact)
    good, failures = _read_all(damaged)
    assert len(failures) == 1 and len(good) == 5
    assert "damaged" in failures[0].error.problem and failures[0].capture_id not in good
    _assert_intact_equal(good, reference)

    result = run("segment", damaged, "-o", tmp_path / "out")
    assert result.returncode == 1 and "Traceback" not in result.stderr
    written = sorted(p.name.split(".")[0] for p in (tmp_path / "out").glob("*.detections.json"))
    assert written == sorted(good)
    recorded = json.loads((tmp_path / "out" / "failures.json").read_text())["failures"]
    assert [f["capture"] for f in recorded] == [failures[0].capture_id]


def test_one_bad_camera_info_costs_no_capture(tmp_path, small_captures, monkeypatch):
    made = rosmsg.MessageFactory.camera_info
    calls = []

    def zero_focal_on_the_third(self, intrinsics, stamp, frame_id):
        calls.append(stamp)
        msg = made(self, intrinsics, stamp, frame_id)
        if len(calls) == 3:
            msg.k[:] = 0.0  # a CameraInfo whose K is all zeros: no camera
        return msg

    monkeypatch.setattr(rosmsg.MessageFactory, "camera_info", zero_focal_on_the_third)
    path = tmp_path / "a.mcap"
    write_mcap(path, small_captures)
    good, failures = _read_all(path)
    assert not failures and len(good) == 6
    assert good["000002"].intrinsics.fx == pytest.approx(154.0)  # the one before stands in


def _square_face(side_m: float):
    from graspctl.pipeline.multimodal.faces import Face

    half = side_m / 2
    corners = np.array([[-half, -half, 0], [-half, half, 0], [half, half, 0], [half, -half, 0]], float)
    return Face(
        0, corners, np.zeros(3), np.array([0, 0, 1.0]), corners[3] - corners[0], corners[1] - corners[0], 0.1
    )


def test_suction_candidates_are_counted_before_they_are_made():
    from graspctl.pipeline.multimodal.sampling import MAX_SUCTION_CANDIDATES, suction_candidates

    # 0.1 m face, 10 mm rings: 5 rings of 6, 12, ..., 30 samples and the centre = 91 (hand-counted)
    assert len(suction_candidates(_square_face(0.1), 0.01).points) == 91
    with pytest.raises(ValueError, match="raise ring_step_m"):
        suction_candidates(_square_face(1.0), 0.001)  # 500 rings: 751,501 candidates
    assert MAX_SUCTION_CANDIDATES < 751_501


def test_dexnet_depth_in_integer_millimetres_reads_as_metres(tmp_path):
    source = shared_data("dexnet-clutter")
    copy = tmp_path / "dexnet"
    shutil.copytree(source, copy)
    metres = np.load(source / "depth_0.npy").squeeze()
    np.save(copy / "depth_0.npy", np.round(metres * 1000).astype(np.int32))
    good, failures = _read_all(copy)
    assert not failures
    read = good["0"].depth
    valid = metres > 0
    assert np.nanmax(np.abs(read[valid] - metres[valid])) <= 0.0005 + 1e-6  # whole millimetres
    assert np.nanmin(read) > 0.5 and np.nanmax(read) < 0.9  # the real frame's 0.538-0.817 m


def test_a_png_whose_header_claims_a_huge_image_is_refused_before_decoding(tmp_path):
    import cv2

    from graspctl.io.image_codec import CodecError, read_image

    path = tmp_path / "huge.png"
    cv2.imwrite(str(path), np.zeros((8, 8), np.uint16))
    data = bytearray(path.read_bytes())
    data[16:24] = (100_000).to_bytes(4, "big") * 2
    path.write_bytes(bytes(data))
    with pytest.raises(CodecError, match=r"100000x100000, over the \d+-pixel limit"):
        read_image(path)


def test_a_cut_off_jpeg_is_refused_not_decoded_half_grey(tmp_path):
    import cv2

    from graspctl.io.image_codec import CodecError, read_image

    path = tmp_path / "cut.jpg"
    cv2.imwrite(str(path), np.full((64, 64, 3), 200, np.uint8))
    whole = path.read_bytes()
    path.write_bytes(whole[: len(whole) // 2])
    with pytest.raises(CodecError, match="truncated JPEG"):
        read_image(path)
    path.write_bytes(whole)
    assert read_image(path).shape == (64, 64, 3)


def test_a_cut_off_mcap_recording_gives_what_it_holds(tmp_path, small_captures):
    intact = tmp_path / "intact.mcap"
    write_mcap(intact, small_captures, SMALL_CHUNKS)
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(intact.read_bytes()[: intact.stat().st_size * 6 // 10])  # no summary, no footer
    reference, _ = _read_all(intact)
    good, failures = _read_all(cut)
    assert 2 <= len(good) < 6 and len(failures) == 1
    assert "the rest is lost" in failures[0].error.problem
    _assert_intact_equal(good, reference)


def test_native_library_chatter_shows_only_with_verbose(tmp_path, small_captures):
    from graspctl.io.folder import write_folder

    folder = tmp_path / "frames"
    write_folder(folder, small_captures[:2])
    depth = folder / "000001.depth.png"
    data = bytearray(depth.read_bytes())
    start = data.index(b"IDAT") + 40  # inside the compressed rows: libpng complains, then fails
    for i in range(start, start + 16):
        data[i] ^= 0xA5
    depth.write_bytes(bytes(data))
    quiet = run("segment", folder, "-o", tmp_path / "a", "-q")
    assert quiet.returncode == 1
    assert all(line.startswith("graspctl: ") for line in quiet.stderr.splitlines()), quiet.stderr
    loud = run("--verbose", "segment", folder, "-o", tmp_path / "b", "-q")
    assert loud.returncode == 1 and "libpng" in loud.stderr, loud.stderr


def test_a_bag_of_organised_point_clouds_gives_captures(tmp_path, small_captures):
    """A depth camera that records only its organised PointCloud2 (one point per pixel, NaN where the
    depth has none): each cloud reads back as the capture it came from, intrinsics fitted to its points."""
    from graspctl.core.pointcloud import PointCloud

    clouds = []
    for capture in small_captures[:3]:
        points = capture.intrinsics.backproject(capture.depth).reshape(-1, 3).astype(np.float32)
        grid = (capture.intrinsics.width, capture.intrinsics.height)
        clouds.append(
            PointCloud(
                points,
                colors=capture.color.reshape(-1, 3),
                frame_id="camera",
                stamp_ns=capture.stamp_ns,
                grid=grid,
            )
        )
    for write, name in ((write_rosbag1, "clouds.bag"), (write_mcap, "clouds.mcap")):
        path = tmp_path / name
        write(path, [], clouds={"/camera/depth/points": clouds})
        good, failures = _read_all(path)
        assert not failures and sorted(good) == ["000000", "000001", "000002"]
        for read, capture in zip((good[k] for k in sorted(good)), small_captures, strict=False):
            assert np.array_equal(np.isnan(read.depth), np.isnan(capture.depth))
            assert np.allclose(
                read.depth[~np.isnan(read.depth)], capture.depth[~np.isnan(capture.depth)], atol=1e-6
            )
            assert np.array_equal(read.color, capture.color)
            assert read.intrinsics.fx == pytest.approx(capture.intrinsics.fx, abs=0.01)
    result = run("segment", tmp_path / "clouds.mcap", "-o", tmp_path / "det", "-q")
    assert result.returncode == 0, result.stderr
    assert len(list((tmp_path / "det").glob("*.detections.json"))) == 3
    unorganised = run("segment", shared_data("bags", "test.bag"), "-o", tmp_path / "lidar", "-q")
    assert unorganised.returncode == 2 and "no image topic" in unorganised.stderr
