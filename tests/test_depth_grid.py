"""The depth sensor's own grid inside the image's: readings repeated over blocks of pixels (depth
registered to a finer colour image) are recognised from the readings alone, and `segment` works on one
pixel per reading, checked on real captures at their own grid, on ARC 2017's registered frames and on
real and synthetic frames whose every reading is repeated by hand."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from graspctl.core.camera import CameraIntrinsics
from graspctl.core.capture import Capture
from graspctl.core.depth_grid import coarse_grid, depth_grid, on_depth_grid, repetition_pitch
from graspctl.io.sources import open_captures
from graspctl.pipeline.segmentation import segment
from graspctl.synth.generate import SynthOptions
from graspctl.synth.render import DepthNoise
from tests.conftest import shared_data


def _repeated(capture: Capture, pitch: float) -> Capture:
    """The capture as depth registered to an image `pitch` times finer gives it: every pixel repeated
    over the block it covers (nearest neighbour), the intrinsics scaled."""
    height, width = capture.depth.shape
    rows = coarse_grid(round(height * pitch), pitch).owners
    cols = coarse_grid(round(width * pitch), pitch).owners
    i = capture.intrinsics
    finer = CameraIntrinsics.from_focal(
        len(cols),
        len(rows),
        i.fx * pitch,
        i.fy * pitch,
        (i.cx + 0.5) * pitch - 0.5,
        (i.cy + 0.5) * pitch - 0.5,
    )

    def grown(image: np.ndarray | None) -> np.ndarray | None:
        return None if image is None else image[np.ix_(rows, cols)]

    return replace(
        capture,
        color=grown(capture.color),
        depth=grown(capture.depth),
        intrinsics=finer,
        metallic_mask=grown(capture.metallic_mask),
        instance_mask=grown(capture.instance_mask),
        workspace_mask=grown(capture.workspace_mask),
    )


def _oblique_stereo(**chosen: int) -> SynthOptions:
    """Tabletop scenes as `synth --preset tabletop --camera oblique --sensor stereo --appearance varied`
    makes them, with the given count, seed or objects per scene."""
    return SynthOptions(
        "tabletop", camera="oblique", noise=DepthNoise.stereo_sensor(), appearance="varied", **chosen
    )


def _first(name: str) -> Capture:
    return next(iter(open_captures(shared_data(name)).captures()))


@pytest.mark.parametrize("name", ["6dof-graspnet", "ycb-video", "graspnet-example", "dexnet-clutter"])
def test_real_captures_at_their_own_grid_have_one_reading_per_pixel(name):
    capture = _first(name)
    assert depth_grid(capture.depth) is None


def test_arc_2017s_registered_depth_repeats_its_readings():
    """ARC 2017's depth is registered to its colour camera: along a row of the first frame readings
    repeat in runs of one to three (834.4, 834.4, 834.4, 834.2, 834.2 mm, ...), about 1.4 pixels each."""
    for capture in open_captures(shared_data("arc2017-bin")).captures():
        grid = depth_grid(capture.depth)
        assert grid is not None
        assert 1.3 <= grid.pitch_x <= 1.55 and 1.3 <= grid.pitch_y <= 1.55


def test_inspect_tells_whether_the_depth_repeats_its_readings():
    """`inspect` (`describe`) reports the pitch of ARC 2017's registered depth and one reading per pixel
    for the 6-DoF GraspNet frames."""
    from graspctl.io.sources import describe

    arc = describe(shared_data("arc2017-bin")).depth_pitch
    assert arc is not None and all(1.3 <= p <= 1.55 for p in arc)
    assert describe(shared_data("6dof-graspnet")).depth_pitch == [1.0, 1.0]


def test_a_real_frame_repeated_by_hand_is_recognised_and_taken_back_to_its_own_grid():
    """The 6-DoF GraspNet cheez-it frame with each reading repeated over 2 x 2 pixels: the pitch is 2,
    and the capture on the sensor's grid is the frame itself, reading for reading. Repeated over 1.5 x
    1.5 pixels (blocks of 2 and 1 in turn), the pitch is found within the 10-15 % the estimate allows."""
    capture = _first("6dof-graspnet")
    repeated = _repeated(capture, 2.0)
    grid = depth_grid(repeated.depth)
    assert grid is not None and (grid.pitch_x, grid.pitch_y) == (2.0, 2.0)
    back = on_depth_grid(repeated, grid)
    np.testing.assert_array_equal(back.depth, capture.depth)
    np.testing.assert_array_equal(back.color, capture.color)
    assert pytest.approx(capture.intrinsics.K) == back.intrinsics.K
    finer = _repeated(capture, 1.5).depth
    for axis in (0, 1):
        assert 1.5 <= repetition_pitch(finer, axis) <= 1.7


def test_segment_on_repeated_readings_finds_what_it_finds_at_the_sensors_grid():
    """The single-object oblique set's first scene (`synth --preset tabletop --per-scene 1 --seed 4100
    --camera oblique --sensor stereo --appearance varied`, a 6 x 6 x 15 cm box) with each reading
    repeated 2 x 2: the same cuboid as at 640x480, and its mask the 640x480 mask repeated."""
    from graspctl.synth.generate import render_scene

    (capture,) = render_scene(_oblique_stereo(seed=4100, per_scene=1), 0)
    (native,) = segment(capture).detections
    (registered,) = segment(_repeated(capture, 2.0)).detections
    assert registered.cuboid.corners == pytest.approx(native.cuboid.corners, abs=1e-9)
    np.testing.assert_array_equal(registered.mask, np.repeat(np.repeat(native.mask, 2, axis=0), 2, axis=1))
    (label,) = capture.labels.objects
    assert np.sort(native.cuboid.extents) == pytest.approx(np.sort(label.cuboid.extents), abs=0.005)


def test_segment_then_plan_on_a_dataset_whose_readings_repeat_gives_the_grasps_of_its_own_grid(tmp_path):
    """Two synthetic oblique stereo scenes written as a dataset, and the same dataset with every image
    repeated 2 x 2 (`camera.json`'s intrinsics doubled): `segment` then `plan` (hcg) give the same
    grasps, pose for pose, on both."""
    import json
    import shutil

    import cv2

    from graspctl.grippers.registry import load_gripper
    from graspctl.io.grasp_json import read_grasps
    from graspctl.pipeline.planning import PlanRequest, plan_source
    from graspctl.pipeline.segment_batch import segment_source
    from graspctl.pipeline.segmentation import SegmentOptions
    from graspctl.synth.generate import write_dataset

    native = write_dataset(tmp_path / "native", _oblique_stereo(count=2, seed=9200))
    finer = tmp_path / "finer"
    shutil.copytree(native, finer)
    camera = json.loads((finer / "captures" / "camera.json").read_text())
    K = camera["K"]
    camera["width"], camera["height"] = 2 * camera["width"], 2 * camera["height"]
    K[0][0], K[1][1], K[0][2], K[1][2] = 2 * K[0][0], 2 * K[1][1], 2 * K[0][2] + 0.5, 2 * K[1][2] + 0.5
    (finer / "captures" / "camera.json").write_text(json.dumps(camera))
    for image in (finer / "captures").glob("*.png"):
        pixels = cv2.imread(str(image), cv2.IMREAD_UNCHANGED)
        cv2.imwrite(str(image), np.repeat(np.repeat(pixels, 2, axis=0), 2, axis=1))
    plans = {}
    for name, data in (("native", native), ("finer", finer)):
        segment_source(data, tmp_path / f"det-{name}", SegmentOptions())
        request = PlanRequest("multimodal", load_gripper("hcg"), tmp_path / f"det-{name}")
        assert not plan_source(data, request, tmp_path / f"grasps-{name}").failed
        plans[name] = sorted((tmp_path / f"grasps-{name}").glob("*.grasps.json"))
    assert len(plans["native"]) == len(plans["finer"]) == 2
    for one, other in zip(plans["native"], plans["finer"], strict=True):
        first, second = read_grasps(one), read_grasps(other)
        assert first.status == second.status
        assert len(first.grasps) == len(second.grasps) > 0
        for a, b in zip(first.grasps, second.grasps, strict=True):
            assert a.object_id == b.object_id and a.modality == b.modality
            np.testing.assert_allclose(a.position, b.position, atol=1e-9)
