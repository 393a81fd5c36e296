"""The learned instance segmenter's parts (full-resolution instances from the network's regions, an
object's own bottom when it rests on another) and evaluate's mask-matched instance figures, each
against scenes whose answer is known by construction."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from graspctl.core.camera import CameraIntrinsics
from graspctl.core.capture import Capture
from graspctl.core.cuboid import Cuboid
from graspctl.core.detection import Detection
from graspctl.core.labels import ObjectLabel, SceneLabels
from graspctl.pipeline.instances.options import NetSegmentOptions
from graspctl.pipeline.instances.segmenter import instance_map
from graspctl.pipeline.msc.net.regions import Regions
from graspctl.pipeline.segmentation import (
    Segmentation,
    SegmentOptions,
    detections_from_labels,
    resting_heights,
    scene_geometry,
)
from graspctl.reports.detection_metrics import evaluate_capture

DEMO = Path(__file__).resolve().parents[1] / "graspctl" / "data" / "demo"
CAMERA = CameraIntrinsics.from_focal(640, 480, 600.0, 600.0, 320.0, 240.0)
TABLE_Z = 0.8  # an overhead camera 0.8 m above the table


def _overhead(boxes: list[tuple[float, float, float, float, float]]) -> tuple[Capture, np.ndarray]:
    """A capture of boxes seen straight down, each (x0, x1, y0, y1, top height above the table, in
    metres, in the camera frame): each pixel sees the highest top its ray meets, else the table. Also
    the labels (H, W) int: i + 1 where box i is seen."""
    rows, cols = np.indices((CAMERA.height, CAMERA.width))
    rays_x, rays_y = (cols + 0.5 - CAMERA.cx) / CAMERA.fx, (rows + 0.5 - CAMERA.cy) / CAMERA.fy
    depth = np.full(rows.shape, TABLE_Z, np.float32)
    labels = np.zeros(rows.shape, np.int32)
    for index, (x0, x1, y0, y1, top) in enumerate(boxes):
        z = TABLE_Z - top
        hit = (rays_x * z >= x0) & (rays_x * z <= x1) & (rays_y * z >= y0) & (rays_y * z <= y1) & (z < depth)
        depth[hit], labels[hit] = z, index + 1
    color = np.full((*rows.shape, 3), 128, np.uint8)
    return Capture("scene", 0, color, depth, CAMERA), labels


def test_an_object_resting_on_another_gets_the_others_top_as_its_bottom():
    # a 4 cm box on the middle of a 5 cm one; beside them, a 3 cm box on the table
    capture, labels = _overhead(
        [
            (-0.06, 0.06, -0.06, 0.06, 0.05),
            (-0.025, 0.025, -0.025, 0.025, 0.09),
            (0.1, 0.16, -0.03, 0.03, 0.03),
        ]
    )
    geometry = scene_geometry(capture, SegmentOptions())
    bottoms = resting_heights(labels, geometry)
    assert set(bottoms) == {2}
    assert bottoms[2] == pytest.approx(0.05, abs=0.002)
    detections = detections_from_labels(capture, geometry, labels, SegmentOptions(), bottoms)
    heights = sorted(float(np.ptp(d.cuboid.corners @ geometry.plane[:3])) for d in detections)
    assert heights == pytest.approx([0.03, 0.04, 0.05], abs=0.003)  # the upper box: 9 cm top, 5 cm bottom


def test_an_object_resting_on_another_is_kept_where_it_shows_beyond_the_tables_seen_hull():
    """A 4 cm box on a 5 cm one (14 cm long) near the edge of where the table is seen, and a 3 cm box on
    the table beyond that edge. With the table's support region cut at image column 355 (as a pile in
    a bin hides the floor's far part, so that what lies high on it shows beyond the floor's image), the
    lower box lies 72 % inside and is kept, the box beside the table lies outside and is dropped, and
    the upper box, outside too, is kept because it rests on the lower one: without its resting height
    it is dropped as well."""
    capture, labels = _overhead(
        [
            (-0.06, 0.08, -0.05, 0.05, 0.05),
            (0.04, 0.065, -0.02, 0.02, 0.09),
            (0.1, 0.16, -0.03, 0.03, 0.03),
        ]
    )
    geometry = scene_geometry(capture, SegmentOptions())
    support = np.zeros(labels.shape, bool)
    support[:, :355] = True
    geometry = replace(geometry, support=support)
    bottoms = resting_heights(labels, geometry)
    assert set(bottoms) == {2}
    inside = [float((support & (labels == i)).sum() / (labels == i).sum()) for i in (1, 2, 3)]
    assert inside[0] > 0.5 and inside[1] < 0.5 and inside[2] == 0.0
    kept = detections_from_labels(capture, geometry, labels, SegmentOptions(), bottoms)
    heights = sorted(float(np.ptp(d.cuboid.corners @ geometry.plane[:3])) for d in kept)
    assert heights == pytest.approx([0.04, 0.05], abs=0.003)  # the upper box from 5 to 9 cm, the lower
    alone = detections_from_labels(capture, geometry, labels, SegmentOptions(), {})
    assert [float(np.ptp(d.cuboid.corners @ geometry.plane[:3])) for d in alone] == pytest.approx(
        [0.05], abs=0.003
    )


def test_boxes_side_by_side_on_the_table_rest_on_nothing():
    capture, labels = _overhead([(-0.1, -0.02, -0.05, 0.05, 0.08), (-0.02, 0.06, -0.05, 0.05, 0.03)])
    assert resting_heights(labels, scene_geometry(capture, SegmentOptions())) == {}


def test_a_box_lying_on_a_smaller_one_rests_on_it_though_the_table_shows_around_it():
    """A 16 x 8 cm box lying from 4 to 9 cm on a 4 x 3 cm block 4 cm high, seen from its front: the
    table shows all round it, so the ring rule finds too little of the block there; but its points
    beside the table (its top, its front side from 4 to 9 cm) all stand 4 cm or more above the table
    while the block's front face, 1 cm before it, runs down to the table. It rests: its lower face is
    put at the median height of the block's points seen below it (the face's, 0.3-3.5 cm), above the
    block's own bottom, so the planner sees the block covered. A box standing there instead, its front
    side seen down to the table, rests on nothing. Points are given directly in the table's frame
    (height = z), each on 2 x 2 pixels."""
    from graspctl.pipeline.segmentation import SceneGeometry

    def grid(x0: float, x1: float, y0: float, y1: float) -> np.ndarray:
        x, y = np.meshgrid(np.arange(x0, x1, 0.002), np.arange(y0, y1, 0.002))
        return np.column_stack([x.ravel(), y.ravel()])

    def wall(x0: float, x1: float, y: float, z0: float, z1: float) -> np.ndarray:
        x, z = np.meshgrid(np.arange(x0, x1, 0.002), np.arange(z0, z1, 0.002))
        return np.column_stack([x.ravel(), np.full(x.size, y), z.ravel()])

    def scene(upper_bottom: float) -> tuple[SceneGeometry, np.ndarray]:
        table = grid(-0.2, 0.2, -0.2, 0.2)
        upper_xy = (np.abs(table[:, 0]) <= 0.08) & (np.abs(table[:, 1]) <= 0.04)
        block_xy = (np.abs(table[:, 0]) <= 0.02) & (table[:, 1] >= -0.05) & (table[:, 1] <= -0.04)
        table = np.column_stack([table[~upper_xy & ~block_xy], np.zeros((~upper_xy & ~block_xy).sum())])
        upper = np.vstack(
            [
                np.column_stack(
                    [grid(-0.08, 0.08, -0.04, 0.04), np.full(len(grid(-0.08, 0.08, -0.04, 0.04)), 0.09)]
                ),
                wall(-0.08, 0.08, -0.04, upper_bottom, 0.09),
            ]
        )
        block = np.vstack(
            [
                np.column_stack(
                    [grid(-0.02, 0.02, -0.05, -0.04), np.full(len(grid(-0.02, 0.02, -0.05, -0.04)), 0.04)]
                ),
                wall(-0.02, 0.02, -0.05, 0.0, 0.04),
            ]
        )
        points = np.vstack([table, upper, block])
        owners = np.concatenate([np.zeros(len(table)), np.full(len(upper), 2), np.full(len(block), 1)])
        image = np.repeat(np.repeat(points[:, None, :], 2, axis=0), 2, axis=1)  # (2n, 2, 3)
        labels = np.repeat(np.repeat(owners.astype(np.int32)[:, None], 2, axis=0), 2, axis=1)
        shape = labels.shape
        height = image[..., 2]
        geometry = SceneGeometry(
            image,
            np.ones(shape, bool),
            np.array([0.0, 0.0, 1.0, 0.0]),
            height,
            0.003,
            height > 0.003,
            None,
            np.zeros(image.shape),
            np.ones(shape, bool),
            None,
        )
        return geometry, labels

    geometry, labels = scene(upper_bottom=0.04)  # lying on the block
    bottoms = resting_heights(labels, geometry)
    assert set(bottoms) == {2} and 0.015 < bottoms[2] < 0.03
    geometry, labels = scene(upper_bottom=0.0)  # standing on the table, its side seen down to it
    assert resting_heights(labels, geometry) == {}


def test_each_object_pixel_goes_to_its_strongest_region():
    capture, _ = _overhead([(-0.1, 0.1, -0.05, 0.05, 0.04)])
    geometry = scene_geometry(capture, SegmentOptions())
    # two regions on the prototypes' 60 x 80 grid (8 pixels a cell): the left half of the box strongly,
    # the right half strongly; both reach weakly over the whole box and onto the table
    probabilities = np.zeros((2, 60, 80), np.float32)
    probabilities[:, 20:40, 20:60] = 0.35
    probabilities[0, 20:40, 20:40] = 0.9
    probabilities[1, 20:40, 40:60] = 0.9
    regions = Regions(probabilities, np.zeros((2, 4)), np.array([0.9, 0.8]))
    labels = instance_map(regions, geometry, NetSegmentOptions(), min_pixels=40)
    box = geometry.above
    assert set(np.unique(labels)) == {0, 1, 2}
    assert not labels[~box].any()  # the table is nobody's, however the regions spill onto it
    cols = np.nonzero(box)[1]
    middle = (cols.min() + cols.max()) / 2
    left, right = box & (np.arange(640)[None] < middle - 16), box & (np.arange(640)[None] > middle + 16)
    assert (labels[left] == 1).all() and (labels[right] == 2).all()


def _object(object_id: str, instance_id: int) -> ObjectLabel:
    box = Cuboid.from_pose_extents(np.eye(3), np.array([0.0, 0.0, 0.8]), np.full(3, 0.05))
    return ObjectLabel(object_id, "box", np.eye(4), cuboid=box, instance_id=instance_id, visible_fraction=1.0)


def _detection(mask: np.ndarray) -> Detection:
    box = Cuboid.from_pose_extents(np.eye(3), np.array([0.0, 0.0, 0.8]), np.full(3, 0.05))
    return Detection("d", "unknown", box, mask=mask)


def test_instance_recall_matches_masks_one_to_one_above_half_iou():
    truth = np.zeros((40, 40), np.int32)
    truth[0:10, 0:10] = 3  # object a: 100 pixels
    truth[20:30, 20:30] = 7  # object b: 100 pixels
    exact = truth == 3
    half = np.zeros_like(exact)
    half[20:30, 25:35] = True  # 50 of b's pixels and 50 outside: IoU 50 / 150
    shifted = np.zeros_like(exact)
    shifted[20:30, 22:32] = True  # 80 of b's: IoU 80 / 120
    labels = SceneLabels([_object("a", 3), _object("b", 7)])
    found = evaluate_capture("c", [_detection(exact), _detection(half)], labels, truth).objects
    assert [o.instance_iou for o in found] == pytest.approx([1.0, 0.0])  # a third of b is no match
    found = evaluate_capture("c", [_detection(shifted), _detection(exact)], labels, truth).objects
    assert [o.instance_iou for o in found] == pytest.approx([1.0, 80 / 120])


def test_segmenter_training_resumes_where_it_stopped_and_starts_from_msc_net(tmp_path):
    """Two epochs on the bundled dense scenes, and the same run stopped after the first and resumed,
    end with the same weights; with no epochs, a network started from msc-net carries msc-net's
    backbone, neck and mask head weight for weight."""
    import shutil

    import torch

    from graspctl.pipeline.instances.train import SegmentTrainOptions, train_segmenter
    from graspctl.pipeline.msc.net.checkpoint import PACKAGED as MSC_NET
    from graspctl.pipeline.msc.net.train import Progress

    dense = DEMO / "dense"
    whole = tmp_path / "whole.pt"
    options = SegmentTrainOptions(epochs=2, batch_size=4, validation_share=0.2, device="cpu")

    def keep_first(record: dict) -> None:
        if record["epoch"] == 2:
            shutil.copy(whole, tmp_path / "after-one.pt")  # still the first epoch's checkpoint

    train_segmenter([dense], whole, options, progress=Progress(on_epoch=keep_first))
    resumed = tmp_path / "resumed.pt"
    shutil.copy(tmp_path / "after-one.pt", resumed)
    shutil.copy(whole.with_name("whole.pt.samples.pt"), resumed.with_name("resumed.pt.samples.pt"))
    history = train_segmenter([dense], resumed, options, resume=True)
    assert [r["epoch"] for r in history] == [1, 2]
    first, second = torch.load(whole, weights_only=True), torch.load(resumed, weights_only=True)
    for name, value in first["state"].items():
        assert torch.allclose(value.float(), second["state"][name].float(), atol=1e-5), name

    started = tmp_path / "started.pt"
    train_segmenter([dense], started, SegmentTrainOptions(epochs=0, device="cpu"), start_from=MSC_NET)
    msc = torch.load(MSC_NET, weights_only=True)["state"]
    mine = torch.load(started, weights_only=True)["state"]
    assert set(mine) == {k for k in msc if not k.startswith("grasp_head")}
    assert all(torch.equal(msc[k], mine[k]) for k in mine)


def test_segment_command_runs_the_learned_segmenter_and_refuses_bad_choices(tmp_path):
    """`segment --method net` writes `segment-net` detections for each capture, the same with two
    worker processes; an unknown method, an
    unknown input or a missing checkpoint is one line naming it, exit 2, and nothing written."""
    from graspctl.io.detections_json import read_detections
    from tests.test_cli import run

    done = run("segment", DEMO / "tabletop", "--method", "net", "-o", tmp_path / "net", "-q")
    assert done.returncode == 0, done.stderr
    files = sorted((tmp_path / "net").glob("*.detections.json"))
    assert len(files) == 2 and all(read_detections(f).detector == "segment-net" for f in files)
    # two worker processes, each with its own network, segment the same
    done = run("segment", DEMO / "tabletop", "--method", "net", "-j", "2", "-o", tmp_path / "two", "-q")
    assert done.returncode == 0, done.stderr
    for one in files:
        first, second = read_detections(one), read_detections(tmp_path / "two" / one.name)
        assert [d.cuboid.corners.tolist() for d in first.detections] == [
            d.cuboid.corners.tolist() for d in second.detections
        ]
    for bad, expected in (
        (["--method", "magic"], "unknown segmentation method"),
        (["--method", "net", "--input", "infrared"], "input must be one of rgbd, depth"),
        (["--method", "net", "--checkpoint", str(tmp_path / "none.pt")], "none.pt: checkpoint not found"),
    ):
        failed = run("segment", DEMO / "tabletop", *bad, "-o", tmp_path / "bad", "-q")
        assert failed.returncode == 2 and expected in failed.stderr, failed.stderr
        assert len(failed.stderr.strip().splitlines()) == 1
        assert not (tmp_path / "bad").exists() or not any((tmp_path / "bad").glob("*.json"))


def _instance_recall(run: Callable[[Capture], Segmentation], captures: list[Capture]) -> tuple[int, int]:
    """Labelled objects found at mask IoU 0.5 by the segmenter `run`, and those expected."""
    found = total = 0
    for capture in captures:
        scored = evaluate_capture(capture.id, run(capture).detections, capture.labels, capture.instance_mask)
        expected = [o for o in scored.objects if o.expected]
        found += sum(bool(o.instance_iou) for o in expected)
        total += len(expected)
    return found, total


def test_the_shipped_segmenter_separates_the_bundled_bins_objects():
    """The bundled bin scenes (objects piled against each other in a bin): the learned segmenter finds
    most labelled objects at mask IoU 0.5, and more than the geometric module, whose cuts merge objects
    touching at one height."""
    from graspctl.io.sources import every_capture, open_captures
    from graspctl.pipeline.instances.segmenter import NetSegmenter
    from graspctl.pipeline.segmentation import segment

    captures = list(every_capture(open_captures(DEMO / "bin")))
    learned, total = _instance_recall(NetSegmenter().segment, captures)
    geometric, _ = _instance_recall(segment, captures)
    assert learned >= 0.6 * total
    assert learned > geometric


def test_the_shipped_segmenter_finds_the_objects_of_real_frames():
    """Real frames, the shipped checkpoint: on YCB-Video each labelled object (the gelatin box, the mug
    that the geometric module merges with the keyboard behind it, the foam brick) at mask IoU >= 0.8
    against the published label image; on Dex-Net's clutter frame each of the four connected
    components of the published foreground mask is one detection of mask IoU >= 0.7; on the
    GraspNet-1Billion frame every detection lies inside the published workspace mask, and no detection
    holds two of the labelled objects' origins."""
    import cv2

    from graspctl.io.sources import every_capture, open_captures
    from graspctl.pipeline.instances.segmenter import NetSegmenter
    from tests.conftest import shared_data

    segmenter = NetSegmenter()
    ycb = next(iter(every_capture(open_captures(shared_data("ycb-video")))))
    scored = evaluate_capture(ycb.id, segmenter.segment(ycb).detections, ycb.labels, ycb.instance_mask)
    assert {o.class_name: o.instance_iou >= 0.8 for o in scored.objects if o.instance_iou is not None} == {
        "009_gelatin_box": True,
        "025_mug": True,
        "061_foam_brick": True,
    }

    folder = shared_data("dexnet-clutter")
    dexnet = next(c for c in every_capture(open_captures(folder)) if c.id == "0")
    masks = [d.mask for d in segmenter.segment(dexnet).detections if d.mask is not None]
    foreground = cv2.imread(str(folder / "segmask_0.png"), cv2.IMREAD_GRAYSCALE) > 0
    count, components = cv2.connectedComponents(foreground.astype(np.uint8))
    objects = [components == k for k in range(1, count) if (components == k).sum() >= 100]
    assert len(objects) == 4
    for obj in objects:
        assert max((obj & m).sum() / (obj | m).sum() for m in masks) >= 0.7

    graspnet = next(iter(every_capture(open_captures(shared_data("graspnet-example")))))
    found = [d.mask for d in segmenter.segment(graspnet).detections if d.mask is not None]
    assert found and graspnet.workspace_mask is not None
    assert all((m & graspnet.workspace_mask).sum() >= 0.9 * m.sum() for m in found)
    k = graspnet.intrinsics
    origins = [o.pose[:3, 3] for o in graspnet.labels.objects]
    pixels = [(round(k.fy * y / z + k.cy), round(k.fx * x / z + k.cx)) for x, y, z in origins]
    assert all(sum(bool(m[r, c]) for r, c in pixels) <= 1 for m in found)
