"""Hostile inputs: pickles and checkpoints that would run code, capture ids that would leave the output
folder, options that would make no sense or take memory without bound."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest
import torch

from graspctl.errors import InputError
from graspctl.io.datasets.graspnet6dof import load_scene
from graspctl.io.folder import FolderSource, write_folder
from graspctl.io.names import named_file, unsafe_reason
from graspctl.io.safe_pickle import load_object_npy
from graspctl.pipeline.msc.net.checkpoint import PACKAGED, read_checkpoint
from graspctl.pipeline.planners import planner_options
from tests.conftest import shared_data
from tests.test_cli import assert_input_error, run


class _Payload:
    """Unpickling this calls os.system: what an attacker would plant in a dataset file."""

    def __init__(self, marker: Path) -> None:
        self.marker = marker

    def __reduce__(self):
        return (os.system, (f"touch {self.marker}",))


def _hostile_npy(path: Path, marker: Path) -> None:
    """A .npy file in 6-DoF GraspNet's layout (a pickled 0-d object array holding a dict) whose dict
    holds the payload."""
    array = np.empty((), dtype=object)
    array[()] = {"depth": np.zeros((4, 4), np.float32), "payload": _Payload(marker)}
    np.save(path, array, allow_pickle=True)


def test_real_graspnet_scene_reads_through_the_restricted_unpickler():
    path = shared_data("6dof-graspnet", "cheezit.npy")
    data = load_object_npy(path)
    with warnings.catch_warnings():  # the Python 2 pickle names numpy.core, which numpy 2 renamed
        warnings.simplefilter("ignore", DeprecationWarning)
        reference = np.load(path, allow_pickle=True, encoding="latin1").item()  # a trusted copy
    assert sorted(data) == sorted(reference)
    assert np.array_equal(data["depth"], reference["depth"], equal_nan=True)
    assert data["smoothed_object_pc"].shape == (34325, 3)


def test_a_crafted_graspnet_npy_is_refused_and_runs_nothing(tmp_path):
    marker = tmp_path / "ran"
    folder = tmp_path / "scenes"
    folder.mkdir()
    _hostile_npy(folder / "evil.npy", marker)
    with pytest.raises(InputError, match=r"refused to load (posix|os)\.system"):
        load_scene(folder / "evil.npy")
    assert not marker.exists()
    result = run("plan", folder, "--planner", "msc-single", "--gripper", "msc4", "-o", tmp_path / "out")
    assert not marker.exists()
    assert "Traceback" not in result.stderr
    assert "refused to load" in result.stderr


def test_a_crafted_checkpoint_is_refused_and_runs_nothing(tmp_path):
    marker = tmp_path / "ran"
    checkpoint = tmp_path / "evil.pt"
    torch.save({"schema": "graspctl.msc-net/1", "payload": _Payload(marker)}, checkpoint)
    with pytest.raises(InputError, match="refused"):
        read_checkpoint(checkpoint)
    assert not marker.exists()


def test_the_shipped_checkpoint_loads_weights_only():
    data = torch.load(PACKAGED, map_location="cpu", weights_only=True)
    assert data["schema"] == "graspctl.msc-net/1"
    assert all(isinstance(v, torch.Tensor) for v in data["state"].values())


def test_a_plain_pickle_with_a_bad_dtype_is_not_a_scene(tmp_path):
    path = tmp_path / "numbers.npy"
    np.save(path, np.arange(5.0))
    with pytest.raises(InputError, match="expected a pickled object array"):
        load_object_npy(path)
    truncated = tmp_path / "cut.npy"
    truncated.write_bytes(shared_data("6dof-graspnet", "mustard.npy").read_bytes()[:5000])
    with pytest.raises(InputError, match="not a readable pickled"):
        load_object_npy(truncated)


@pytest.mark.parametrize("name", ["../escaped", "/etc/passwd", "a/b", "..", ".", "", "x\ny", "a\\b", "n\0"])
def test_unsafe_names_are_refused(tmp_path, name):
    assert unsafe_reason(name) is not None
    with pytest.raises(InputError):
        named_file(tmp_path, name, ".grasps.json")


@pytest.mark.parametrize("name", ["000001", "input-0", "mug_1", "scene 3", "frame:12", "..hidden"])
def test_ordinary_names_are_kept(tmp_path, name):
    assert named_file(tmp_path, name, ".grasps.json") == tmp_path / f"{name}.grasps.json"


def test_a_frame_id_that_leaves_the_folder_is_refused_and_nothing_is_written_outside(tmp_path, captures):
    data = tmp_path / "data"
    write_folder(data, captures[:2])
    frames = json.loads((data / "frames.json").read_text())
    frames["frames"][0]["id"] = "../escaped"
    (data / "frames.json").write_text(json.dumps(frames))
    shutil.copy(data / f"{captures[0].id}.color.png", tmp_path / "escaped.color.png")
    shutil.copy(data / f"{captures[0].id}.depth.png", tmp_path / "escaped.depth.png")
    with pytest.raises(InputError, match="path separator"):
        FolderSource(data)
    out = tmp_path / "out" / "det"
    result = run("segment", data, "-o", out, "-q")
    assert_input_error(result, data / "frames.json", "path separator")
    written = [p for p in tmp_path.rglob("*") if p.is_file() and not p.is_relative_to(data)]
    assert sorted(p.name for p in written) == ["escaped.color.png", "escaped.depth.png"]


def test_duplicate_frame_ids_are_refused(tmp_path, captures):
    data = tmp_path / "data"
    write_folder(data, captures[:2])
    frames = json.loads((data / "frames.json").read_text())
    frames["frames"][1]["id"] = frames["frames"][0]["id"]
    (data / "frames.json").write_text(json.dumps(frames))
    with pytest.raises(InputError, match="listed twice"):
        FolderSource(data)


def test_a_negative_depth_scale_is_refused(tmp_path, captures):
    data = tmp_path / "data"
    write_folder(data, captures[:1])
    camera = json.loads((data / "camera.json").read_text()) | {"depth_scale": -0.001}
    (data / "camera.json").write_text(json.dumps(camera))
    with pytest.raises(InputError, match="depth_scale must be a positive number"):
        FolderSource(data)


@pytest.mark.parametrize(
    ("planner", "key", "value", "words"),
    [
        ("multimodal", "stride_m", "0", "stride_m must be at least 0.001"),
        ("multimodal", "ring_step_m", "1e-5", "ring_step_m must be at least 0.001"),
        ("multimodal", "free_share", "nan", "free_share must be a finite number"),
        ("multimodal", "modalities", "teleport", "modalities must be one of"),
        ("multimodal", "max_grasps_per_object", "-1", "max_grasps_per_object must be at least 0"),
        ("multimodal", "descent_m", "-0.2", "descent_m must be at least 0"),
        ("multimodal", "grasp_weights.smaller_side", "-1", "smaller_side must be at least 0"),
        ("multimodal", "grasp_weights.width", "1", "not a multimodal option"),
        ("spheres", "positions", "-5", "positions must lie in"),
        ("spheres", "grid_steps", "0", "grid_steps must lie in"),
        ("spheres", "power", "nan", "power must be a finite number"),
        ("spheres", "sampling", "bogus", "sampling must be one of"),
        ("msc-net", "device", "tpu9", "device must be auto, cpu, cuda"),
    ],
)
def test_bad_planner_options_name_the_option(planner, key, value, words):
    with pytest.raises(InputError, match=words):
        planner_options(planner, {key: value})


def test_a_field_of_nested_options_is_set_by_its_dotted_name():
    options = planner_options("multimodal", {"grasp_weights.smaller_side": "0", "stride_m": "0.02"})
    assert options.grasp_weights.smaller_side == 0.0 and options.grasp_weights.barycenter == 1.0
    assert options.stride_m == 0.02


def test_a_bad_option_on_the_command_line_is_one_line_and_exit_2(tmp_path):
    result = run(
        "plan",
        shared_data("ycb-video"),
        "--planner",
        "multimodal",
        "--gripper",
        "hcg",
        "--gt-detections",
        "--param",
        "ring_step_m=1e-5",
        "-o",
        tmp_path / "out",
    )
    assert_input_error(result, Path("--param"), "ring_step_m must be at least 0.001")


def run_env(args: list, env: dict) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "graspctl", *map(str, args)],
        capture_output=True,
        text=True,
        timeout=120,
        env=env,
    )


def test_an_image_over_the_size_limit_is_refused_before_any_work(tmp_path, captures):
    """With the limit below 640x480 the folder's camera.json is refused before any image is read, and
    in a source that does not declare its size (a dataset layout) each image by its PNG header, by name
    (in failures.json); no detection file is written, nothing is allocated for it."""
    data = tmp_path / "data"
    write_folder(data, captures[:2])
    out = tmp_path / "det"
    env = os.environ | {"GRASPCTL_MAX_PIXELS": "100000"}
    result = subprocess.run(
        [sys.executable, "-m", "graspctl", "segment", str(data), "-o", str(out), "-q"],
        capture_output=True,
        text=True,
        timeout=120,
        env=env,
    )
    assert_input_error(result, data / "camera.json", "over the 100000-pixel limit")
    assert not list(out.glob("*.detections.json"))
    arc = tmp_path / "arc"
    shutil.copytree(shared_data("arc2017-bin"), arc)
    result = run_env(["segment", arc, "-o", tmp_path / "arc-det", "-q"], env)
    assert result.returncode == 2 and "Traceback" not in result.stderr
    failures = json.loads((tmp_path / "arc-det" / "failures.json").read_text())["failures"]
    assert [f["capture"] for f in failures] == ["input-0", "input-1"]
    assert all("header says it is 640x480, over the 100000-pixel limit" in f["reason"] for f in failures)


def _children(pid: int) -> set[int]:
    try:
        return {int(c) for c in Path(f"/proc/{pid}/task/{pid}/children").read_text().split()}
    except OSError:
        return set()


def _alive(pid: int) -> bool:
    try:
        return Path(f"/proc/{pid}/stat").read_text().split()[2] != "Z"
    except OSError:
        return False


@pytest.mark.skipif(not Path("/proc/self/task").is_dir(), reason="needs Linux /proc to list child processes")
def test_workers_end_when_their_parent_is_killed(tmp_path, captures):
    import signal
    import time

    many = tmp_path / "many"
    write_folder(many, [captures[i % 3] for i in range(3)])
    frames = json.loads((many / "frames.json").read_text())
    frames["frames"] = [dict(frames["frames"][i % 3], id=f"{i:06d}") for i in range(200)]
    for i in range(3, 200):  # 200 frames that reuse three images' files
        for kind in ("color", "depth"):
            os.link(many / f"{i % 3:06d}.{kind}.png", many / f"{i:06d}.{kind}.png")
    (many / "frames.json").write_text(json.dumps(frames))
    parent = subprocess.Popen(
        [sys.executable, "-m", "graspctl", "segment", many, "--jobs", "2", "-o", tmp_path / "out"],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    deadline = time.monotonic() + 60
    workers: set[int] = set()
    while time.monotonic() < deadline and len(workers) < 2:
        workers = _children(parent.pid)
        time.sleep(0.05)
    assert len(workers) >= 2, "the workers never started"
    parent.send_signal(signal.SIGKILL)
    parent.wait()
    deadline = time.monotonic() + 10
    while time.monotonic() < deadline and any(_alive(w) for w in workers):
        time.sleep(0.1)
    assert not any(_alive(w) for w in workers), "a worker outlived its parent"
