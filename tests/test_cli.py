"""The command line: help, version, `inspect` on every real input, and one-line errors with exit code 2."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from graspctl import __version__
from graspctl.io.bag_writer import write_mcap, write_rosbag1, write_rosbag2
from graspctl.io.folder import write_folder
from scripts.same_outputs import same_values
from tests.conftest import shared_data


def run(*args: str | Path) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "graspctl", *map(str, args)], capture_output=True, text=True, timeout=120
    )


def inspect_json(path: Path) -> dict:
    result = run("inspect", path, "--json")
    assert result.returncode == 0, result.stderr
    return json.loads(result.stdout)


def assert_input_error(result: subprocess.CompletedProcess, path: Path, words: str) -> None:
    assert result.returncode == 2, result.stdout + result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1, result.stderr
    assert str(path) in lines[0] and words in lines[0], lines[0]
    assert "Traceback" not in result.stderr


def test_help_and_version():
    result = run("--help")
    assert result.returncode == 0 and "inspect" in result.stdout
    assert "Example: graspctl inspect" in run("inspect", "--help").stdout
    assert run("--version").stdout.strip() == f"graspctl {__version__}"


def test_inspect_real_inputs():
    bag = inspect_json(shared_data("bags", "test.bag"))
    assert bag["format"] == "rosbag1" and bag["captures"] == 0
    assert {t["name"]: t["count"] for t in bag["topics"]} == {
        "/base_pose_ground_truth": 5,
        "/base_scan": 5,
        "/luminar_pointcloud": 5,
    }
    assert [c["points"] for c in bag["point_clouds"]] == [35707, 36055, 36267, 36457, 36336]
    assert "no image topic" in bag["notes"][0]

    ycb = inspect_json(shared_data("ycb-video"))
    assert (ycb["format"], ycb["captures"], ycb["resolution"], ycb["labelled_objects"]) == (
        "ycb-video",
        1,
        [640, 480],
        3,
    )
    assert ycb["depth_range_m"] == pytest.approx([0.495, 1.569], abs=1e-3)
    assert ycb["intrinsics"]["K"][0][0] == pytest.approx(1066.778, abs=1e-3)

    arc = inspect_json(shared_data("arc2017-bin"))
    assert (arc["captures"], arc["world_pose"], arc["labels"]) == (2, True, False)
    dexnet = inspect_json(shared_data("dexnet-clutter"))
    assert dexnet["depth_range_m"] == pytest.approx([0.538, 0.817], abs=1e-3)
    graspnet = inspect_json(shared_data("6dof-graspnet"))
    assert graspnet["captures"] == 2 and graspnet["depth_range_m"] == pytest.approx([0.362, 0.899], abs=1e-3)

    sets = inspect_json(shared_data("sorour-3view"))
    assert {s["name"]: s["views"] for s in sets["point_clouds"]}["mug"] == [114248, 114820, 107944]
    mug = inspect_json(shared_data("sorour-3view", "mug_0.pcd"))["point_clouds"][0]
    assert (mug["points"], mug["fields"], mug["data"]) == (114248, ["x", "y", "z"], "ascii")

    human = run("inspect", shared_data("ycb-video"))
    assert human.returncode == 0 and "1066.778" in human.stdout and "0.495 - 1.569 m" in human.stdout


def test_inspect_written_bag_reports_pairing(tmp_path, captures):
    write_rosbag2(tmp_path / "bag", captures)
    summary = inspect_json(tmp_path / "bag")
    assert summary["format"] == "rosbag2 (mcap)" and summary["captures"] == 3
    assert summary["unpaired"] == {"color": 0, "depth": 0} and summary["world_pose"]
    lo, hi = summary["depth_range_m"]
    assert lo == pytest.approx(float(np.nanmin([c.depth for c in captures])), abs=1e-6)
    assert hi == pytest.approx(float(np.nanmax([c.depth for c in captures])), abs=1e-6)


def test_missing_path_and_unknown_format(tmp_path):
    assert_input_error(run("inspect", tmp_path / "nothing.bag"), tmp_path / "nothing.bag", "no such file")
    (tmp_path / "notes.txt").write_text("hello")
    assert_input_error(run("inspect", tmp_path / "notes.txt"), tmp_path / "notes.txt", "unknown format")


@pytest.mark.parametrize("container", ["bag", "mcap"])
def test_truncated_bag(tmp_path, captures, container):
    path = tmp_path / f"cut.{container}"
    (write_rosbag1 if container == "bag" else write_mcap)(path, captures)
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])
    result = run("inspect", path)
    assert_input_error(result, path, "")
    assert any(w in result.stderr for w in ("damaged", "not a readable", "the file ends or breaks"))


def test_garbage_bag(tmp_path):
    path = tmp_path / "noise.bag"
    path.write_bytes(np.random.default_rng(0).bytes(4096))
    assert_input_error(run("inspect", path), path, "not a readable bag")


def test_no_image_topic(tmp_path, captures):
    """A bag with only CameraInfo: nothing to pair."""
    from graspctl.io.bag_writer import BagWriteOptions

    write_rosbag2(tmp_path / "b", captures, BagWriteOptions())
    from rosbags.rosbag2 import Reader, Writer
    from rosbags.typesys import Stores, get_typestore

    typestore = get_typestore(Stores.ROS2_HUMBLE)
    with Reader(tmp_path / "b") as reader, Writer(tmp_path / "info_only", version=9) as writer:
        for conn in [c for c in reader.connections if c.msgtype == "sensor_msgs/msg/CameraInfo"]:
            out = writer.add_connection(conn.topic, conn.msgtype, typestore=typestore)
            for _, stamp, raw in reader.messages(connections=[conn]):
                writer.write(out, stamp, raw)
    assert_input_error(run("inspect", tmp_path / "info_only"), tmp_path / "info_only", "no image topic")


def test_unsupported_encoding(tmp_path, captures):
    from rosbags.rosbag2 import Writer
    from rosbags.typesys import Stores, get_typestore

    from graspctl.io import rosmsg
    from graspctl.io.bag_writer import BagWriteOptions, capture_messages

    typestore = get_typestore(Stores.ROS2_HUMBLE)
    factory = rosmsg.MessageFactory(typestore)
    options = BagWriteOptions()
    path = tmp_path / "yuv"
    with Writer(path, version=9) as writer:
        conns = {t: writer.add_connection(t, m, typestore=typestore) for t, m in options.topics.items()}
        for topic, msgtype, stamp, msg in capture_messages(captures, factory, options):
            if topic == options.color_topic:
                msg.encoding = "yuv422"
            writer.write(conns[topic], stamp, typestore.serialize_cdr(msg, msgtype))
    assert_input_error(run("inspect", path), path, "unsupported image encoding 'yuv422'")


def test_color_depth_size_mismatch(tmp_path, captures):
    import cv2

    write_folder(tmp_path / "cap", captures)
    depth_file = tmp_path / "cap" / "000001.depth.png"
    depth = cv2.imread(str(depth_file), cv2.IMREAD_UNCHANGED)
    cv2.imwrite(str(depth_file), depth[:240, :320])
    assert_input_error(run("inspect", tmp_path / "cap"), depth_file, "colour/depth size mismatch")


def test_empty_source(tmp_path, captures):
    write_folder(tmp_path / "cap", captures[:1])
    for frame in (tmp_path / "cap").glob("000000.*"):
        frame.unlink()
    (tmp_path / "cap" / "frames.json").unlink()
    assert_input_error(run("inspect", tmp_path / "cap"), tmp_path / "cap", "empty")


def test_inputs_are_not_modified(tmp_path, captures):
    write_rosbag1(tmp_path / "a.bag", captures)
    before = (tmp_path / "a.bag").read_bytes()
    run("inspect", tmp_path / "a.bag")
    assert (tmp_path / "a.bag").read_bytes() == before


def test_bundled_demo_data_is_what_synth_makes(tmp_path):
    """The shipped demo datasets are `graspctl synth --count 2 --seed 2026 --objects parametric` output."""
    from graspctl.io.sources import open_captures
    from graspctl.synth.generate import SynthOptions, write_dataset
    from graspctl.synth.presets import PRESETS

    demo = Path(__import__("graspctl").__file__).parent / "data" / "demo"
    assert sorted(p.name for p in demo.iterdir()) == sorted(PRESETS)
    summary = inspect_json(demo / "single-3view")
    assert (summary["format"], summary["captures"], summary["labels"]) == ("dataset (folder)", 6, True)
    fresh = write_dataset(
        tmp_path / "tabletop", SynthOptions("tabletop", count=2, seed=2026, objects="parametric")
    )
    for shipped, made in zip(
        open_captures(demo / "tabletop").captures(), open_captures(fresh).captures(), strict=True
    ):
        # OpenBLAS picks its kernels by CPU, so poses agree to the last bits only and a ray that grazes
        # an edge may land on either side of it: a handful of pixels, one depth step, may differ
        assert same_values(shipped.labels.to_dict(), made.labels.to_dict())
        assert (shipped.color != made.color).any(axis=-1).sum() <= GRAZING_PIXELS
        assert np.array_equal(np.isnan(shipped.depth), np.isnan(made.depth))
        changed = np.abs(np.nan_to_num(shipped.depth) - np.nan_to_num(made.depth))
        assert (changed > 0).sum() <= GRAZING_PIXELS and changed.max() <= 0.0011


GRAZING_PIXELS = 10


def test_synth_at_1280x720_with_registered_depth(tmp_path):
    """`synth --resolution 1280x720 --depth-pitch 1.5` writes 1280x720 captures whose dataset.json says
    how the depth was registered; a resolution that is no WxH is one line and exit 2."""
    import json

    out = tmp_path / "hd"
    result = run(
        "synth", "--preset", "tabletop", "--count", "1", "--objects", "parametric", "--sensor", "stereo",
        "--resolution", "1280x720", "--depth-pitch", "1.5", "-o", out, "-q",
    )  # fmt: skip
    assert result.returncode == 0, result.stderr
    meta = json.loads((out / "dataset.json").read_text())
    assert (meta["intrinsics"]["width"], meta["intrinsics"]["height"]) == (1280, 720)
    assert meta["noise"]["depth_pitch_px"] == 1.5
    bad = run("synth", "--preset", "tabletop", "--resolution", "1280by720", "-o", tmp_path / "x")
    assert bad.returncode == 2
    assert "resolution must be WIDTHxHEIGHT" in bad.stderr and len(bad.stderr.strip().splitlines()) == 1
