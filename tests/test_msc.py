"""The multi-cup planners: the surface homography (eqs. 1-6) and cup activation against hand-derived
geometry, the rotated-IoU loss against known overlaps, the network's shapes and a training step, and
the planners end to end on synthetic bins (judged on the true meshes) and on real depth."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
import torch

from graspctl.core.camera import CameraIntrinsics
from graspctl.core.capture import Capture
from graspctl.core.physics import GRAVITY_M_S2 as GRAVITY
from graspctl.grippers.registry import load_gripper
from graspctl.io.grasp_json import read_grasps
from graspctl.io.sources import open_captures
from graspctl.pipeline.msc.cups import CupLayout, activation, disk_samples, on_mask_ratios
from graspctl.pipeline.msc.homography import SurfaceView, apply_homography, feature_scale, scaled_intrinsics
from graspctl.pipeline.msc.net.checkpoint import INFERENCE_THREADS, inference_threads
from graspctl.pipeline.msc.net.model import MultipleCupSuctionNet, NetConfig, surface_grids, warp_features
from graspctl.pipeline.msc.net.rotated_iou import rotated_iou, rotated_iou_loss
from graspctl.pipeline.msc.net.samples import Sample, SurfaceLabel
from graspctl.pipeline.msc.net.targets import grasp_loss, mask_loss
from graspctl.pipeline.msc.scoring import stability
from tests.conftest import shared_data
from tests.test_cli import run

DEMO = Path(__import__("graspctl").__file__).parent / "data" / "demo"
K = np.array([[600.0, 0, 320], [0, 600.0, 240], [0, 0, 1]])


def _turned_about_x(angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def test_homography_maps_surface_centre_and_corners_as_computed_by_hand():
    # a plane facing the camera 0.8 m away: c2 is 1 m behind it along the approach (+z)
    centre = np.array([0.1, -0.05, 0.8])
    view = SurfaceView(np.eye(3), centre, K)
    assert np.allclose(view.camera_pose()[:3, 3], [0.1, -0.05, -0.2])
    G = view.pixel_homography()
    in_image = K @ centre
    assert np.allclose(apply_homography(G, in_image[:2] / in_image[2]), [320, 240])
    corner = centre + np.array([0.05, 0.03, 0.0])
    pixel = (K @ corner)[:2] / corner[2]
    assert np.allclose(pixel, [432.5, 225.0])  # 600 x 0.15 / 0.8 + 320, 600 x -0.02 / 0.8 + 240
    # seen from 1 m straight on, an offset of (5, 3) cm is (30, 18) pixels from the principal point
    assert np.allclose(apply_homography(G, pixel), [350, 258])
    # a plane tilted by 30 degrees: the same holds in its own in-plane axes
    tilted = SurfaceView(_turned_about_x(math.radians(30)), np.array([0.0, 0.05, 0.7]), K)
    corner = tilted.point(np.array([[-0.04, 0.02]]))[0]
    pixel = (K @ corner)[:2] / corner[2]
    assert np.allclose(apply_homography(tilted.pixel_homography(), pixel), [320 - 24, 240 + 12])
    # eqs. (5)-(6): a feature map of 40 x 30 cells for a 640 x 480 image
    assert feature_scale((480, 640), (30, 40)) == pytest.approx(1 / 16)
    assert np.allclose(scaled_intrinsics(K, 0.5)[:2], K[:2] / 2)
    small = apply_homography(tilted.pixel_homography(0.5), pixel / 2)
    assert np.allclose(small, [(320 - 24) / 2, (240 + 12) / 2])


def test_cup_activation_on_crafted_masks():
    gripper = load_gripper("msc4")
    layout = CupLayout.of(gripper)
    assert layout.radius == pytest.approx(0.01) and layout.symmetry_period() == pytest.approx(math.pi / 2)
    view = SurfaceView(np.eye(3), np.array([0.0, 0.0, 0.6]), K)
    mask = np.zeros((480, 640), dtype=bool)
    mask[:, :320] = True  # the surface covers the image's left half: x < 0 on the plane
    samples = disk_samples(64)
    # hand 25 mm left of the edge: the left cups (x = -50 mm) are fully on, the right ones sit on the edge
    cups = layout.cup_offsets(np.array([[-0.025, 0.0]]), np.array([0.0]))
    ratios = on_mask_ratios(mask, view, cups, layout.radius, samples)[0]
    assert np.allclose(ratios[[0, 2]], 1.0)
    assert np.allclose(ratios[[1, 3]], 0.5, atol=0.1)
    assert activation(ratios[None])[0].tolist() == [1, 0, 1, 0]
    # a quarter turn swaps which cups are where, but the pattern still follows the mask
    turned = layout.cup_offsets(np.array([[-0.025, 0.0]]), np.array([math.pi / 2]))
    pattern = activation(on_mask_ratios(mask, view, turned, layout.radius, samples))[0]
    assert pattern.sum() == 2 and pattern.tolist() != [1, 0, 1, 0]
    # fully inside: all four on
    inside = layout.cup_offsets(np.array([[-0.1, 0.0]]), np.array([0.3]))
    assert activation(on_mask_ratios(mask, view, inside, layout.radius, samples))[0].tolist() == [1, 1, 1, 1]


def test_stability_on_hand_built_configurations():
    layout = CupLayout(np.array([[0.0, 0.0]]), 0.01, 5.0, (0.03, 0.03))
    one = np.array([[1]])
    cup = np.zeros((1, 1, 2))
    # 5 N against twice 0.1 kg's weight: full marks; against twice 0.5 kg's: 5 / 9.81
    assert stability(one, cup, layout, np.zeros(2), 0.1, 2.0)[0] == pytest.approx(1.0)
    assert stability(one, cup, layout, np.zeros(2), 0.5, 2.0)[0] == pytest.approx(5 / (2 * 0.5 * GRAVITY))
    # centre of mass 5 mm from the cup: torque 0.1 g x 0.005 against 5 N x 0.01 m
    expected = 1 - 0.1 * GRAVITY * 0.005 / (5 * 0.01)
    assert stability(one, cup, layout, np.array([0.005, 0.0]), 0.1, 2.0)[0] == pytest.approx(expected)
    assert stability(np.array([[0]]), cup, layout, np.zeros(2), 0.1, 2.0)[0] == 0.0


def test_rotated_iou_against_known_overlaps():
    boxes = torch.tensor(
        [[0, 0, 1, 1, 0.0], [0, 0, 1, 1, 0.0], [0, 0, 1, 1, 0.0], [0, 0, 2, 1, 0.3], [0, 0, 1, 1, 0.0]]
    )
    others = torch.tensor(
        [
            [0, 0, 1, 1, 0.0],
            [0.5, 0, 1, 1, 0.0],
            [0, 0, 1, 1, math.pi / 4],
            [0, 0, 2, 1, 0.3 + math.pi],
            [3, 0, 1, 1, 0],
        ]
    )
    octagon = 2 * (math.sqrt(2) - 1)  # a unit square and the same turned by 45 degrees share this area
    expected = [1.0, 1 / 3, octagon / (2 - octagon), 1.0, 0.0]
    assert rotated_iou(boxes, others).tolist() == pytest.approx(expected, abs=1e-5)
    predicted = torch.tensor([[0.3, 0.1, 1.0, 1.0, 0.2]], requires_grad=True)
    loss = rotated_iou_loss(predicted, torch.tensor([[0.0, 0.0, 1.0, 1.0, 0.0]]))
    loss.backward()
    assert loss.item() > 0 and predicted.grad[0, 0] > 0  # moving left (towards the target) lowers it


def test_network_output_shapes_and_surface_warp():
    config = NetConfig()
    model = MultipleCupSuctionNet(config).eval()
    with torch.no_grad():
        (prototypes, outputs), features = model(torch.zeros(1, config.in_channels, 240, 320))
        assert prototypes.shape == (1, config.prototypes, 60, 80)
        assert [tuple(o.shape) for o in outputs] == [(1, 21, 30, 40), (1, 21, 15, 20), (1, 21, 8, 10)]
        assert [tuple(f.shape) for f in features] == [(1, 64, 30, 40), (1, 64, 15, 20), (1, 64, 8, 10)]
        view = SurfaceView(np.eye(3), np.array([0.0, 0.0, 1.0]), K)
        grids = [
            surface_grids(view, (480, 640), tuple(f.shape[-2:]), n)[None]
            for f, n in zip(features, config.windows, strict=True)
        ]
        warped = warp_features(features, grids)
        assert [tuple(w.shape) for w in warped] == [(1, 64, 16, 16), (1, 64, 8, 8), (1, 64, 4, 4)]
        assert tuple(model.grasp_head(warped[0]).shape) == (1, 6, 16, 16)
    # a surface 1 m away, seen straight on, is its own view: the warp is the identity around the centre
    ramp = torch.arange(40.0).repeat(30, 1)[None, None]
    grid = surface_grids(view, (480, 640), (30, 40), 16)[None]
    sampled = torch.nn.functional.grid_sample(ramp, grid, align_corners=False)[0, 0]
    assert torch.allclose(sampled[8, 1:] - sampled[8, :-1], torch.ones(15), atol=1e-4)


def _toy_sample() -> Sample:
    image = torch.zeros(NetConfig().in_channels, 240, 320)
    image[:, 80:160, 100:220] = 1.0
    surface_map = np.zeros((60, 80), dtype=np.int16)
    surface_map[20:40, 25:55] = 1
    label = SurfaceLabel(
        np.eye(3), np.array([0.0, 0.0, 0.7]), np.array([100.0, 80, 220, 160]), np.array([5, -3, 48, 48, 0.2])
    )
    return Sample("toy", image.half(), surface_map, [label], K, (480, 640))


def test_a_training_step_lowers_the_loss_on_a_fixed_batch():
    torch.manual_seed(0)
    model = MultipleCupSuctionNet(NetConfig())
    sample = _toy_sample()
    rng = np.random.default_rng(0)
    optimizer = torch.optim.AdamW(model.parameters(), lr=2e-3)
    losses = []
    for _ in range(6):
        (prototypes, outputs), _ = model(sample.image.float()[None])
        loss, _ = mask_loss(prototypes, outputs, [sample.regions()], rng)
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
        losses.append(loss.item())
    assert losses[-1] < 0.7 * losses[0]
    features = torch.randn(4, 64, 16, 16)
    target = torch.tensor([[7.5, 8.0, 3.0, 3.0, 0.1]] * 3 + [[float("nan")] * 5])
    head_optimizer = torch.optim.AdamW(model.grasp_head.parameters(), lr=2e-3)
    first = None
    for _ in range(10):
        loss, _ = grasp_loss([model.grasp_head(features)], [target], [(3.0, 3.0)], math.pi / 2)
        head_optimizer.zero_grad()
        loss.backward()
        head_optimizer.step()
        first = first if first is not None else loss.item()
    assert loss.item() < first


def _evaluate(tmp_path: Path, out: Path, labels: Path) -> dict:
    report = run("evaluate", out, "--labels", labels, "-o", tmp_path / f"report-{out.name}", "--json")
    assert report.returncode == 0, report.stderr
    rows = [r for r in json.loads(report.stdout)["rows"] if r["kind"] == "grasps"]
    assert len(rows) == 1
    return rows[0]


@pytest.mark.parametrize("planner", ["msc", "msc-single", "msc-footprint", "msc-net"])
def test_msc_planners_on_the_demo_bin_seal_on_the_true_meshes(tmp_path, planner):
    out = tmp_path / planner
    extra = ["--gt-detections"] if planner == "msc" else []
    result = run("plan", DEMO / "msc-bin", "--planner", planner, "--gripper", "msc4", "-o", out, "-q", *extra)
    assert result.returncode == 0, result.stderr
    row = _evaluate(tmp_path, out, DEMO / "msc-bin")
    assert row["n"] == 2 and row["success_rate"] == 1.0 and row["n_multi_cup"] == 2
    assert "off_target_rate" in row
    plan = read_grasps(sorted(out.glob("*.grasps.json"))[0])
    best = plan.best
    assert best.modality == "multi_cup" and len(best.cup_pattern) == 4
    assert len(best.contacts) == sum(best.cup_pattern) >= 1
    assert np.linalg.det(best.rotation) == pytest.approx(1.0)
    if planner == "msc-single":
        assert best.cup_pattern == [1, 0, 0, 0]


def test_msc_cli_errors(tmp_path):
    for args, problem in [
        (["--planner", "msc", "--gripper", "hcg", "--gt-detections"], "not a multi-cup hand"),
        (["--planner", "msc-net", "--gripper", "msc4", "--gt-detections"], "takes no detections"),
        (
            ["--planner", "msc-net", "--gripper", "msc4", "--param", f"checkpoint={tmp_path / 'none.pt'}"],
            "none.pt",
        ),
    ]:
        result = run("plan", DEMO / "msc-bin", *args, "-o", tmp_path / "out", "-q")
        assert result.returncode == 2 and problem in result.stderr and "Traceback" not in result.stderr


def test_depth_only_baselines_pick_objects_in_real_clutter():
    """Dex-Net's real Primesense clutter, with its foreground mask as the workspace (as Dex-Net's own
    examples take it): the chosen cups lie on the objects and approach from above; with depth alone
    the flattest things in view are the robot's hardware."""
    from graspctl.pipeline.msc.footprint import FootprintOptions, FootprintPlanner
    from graspctl.pipeline.msc.single_cup import SingleCupOptions, SingleCupPlanner

    gripper = load_gripper("msc4")
    planners = [
        SingleCupPlanner(gripper, SingleCupOptions(use_instance_mask=True)),
        FootprintPlanner(gripper, FootprintOptions(use_instance_mask=True)),
    ]
    for capture in open_captures(shared_data("dexnet-clutter")).captures():
        foreground = capture.instance_mask > 0
        down = -np.asarray(capture.T_world_camera)[2, :3]
        for planner in planners:
            best = planner.plan(capture).best
            assert best is not None, type(planner).__name__
            pixels = np.rint(capture.intrinsics.project(best.contacts)).astype(int)
            assert foreground[pixels[:, 1], pixels[:, 0]].all(), type(planner).__name__
            assert best.approach @ down > math.cos(math.radians(30)), type(planner).__name__
        unrestricted = SingleCupPlanner(gripper, SingleCupOptions(objects_only=False)).plan(capture).best
        pixels = np.rint(capture.intrinsics.project(unrestricted.contacts)).astype(int)
        assert not foreground[pixels[:, 1], pixels[:, 0]].any()


def test_depth_only_baselines_keep_to_the_objects_on_the_table_in_the_real_ycb_video_frame():
    """The YCB-Video frame (no camera pose, an oblique view of a desk): by default the depth-only
    planners put their cups only on what stands on the table, and every active cup of their rank-0
    grasps lands on a labelled object (the dataset's own instance mask); with depth alone the
    footprint planner's cups land on the desk itself, the flattest thing in view."""
    from graspctl.pipeline.msc.footprint import FootprintOptions, FootprintPlanner
    from graspctl.pipeline.msc.single_cup import SingleCupPlanner

    capture = next(iter(open_captures(shared_data("ycb-video")).captures()))
    gripper = load_gripper("msc4")

    def labelled(grasp) -> np.ndarray:
        active = np.asarray(grasp.contacts)
        pixels = np.rint(capture.intrinsics.project(active)).astype(int)
        return capture.instance_mask[pixels[:, 1], pixels[:, 0]] > 0

    for planner in (SingleCupPlanner(gripper), FootprintPlanner(gripper)):
        best = planner.plan(capture).best
        assert best is not None and labelled(best).all(), type(planner).__name__
    alone = FootprintPlanner(gripper, FootprintOptions(objects_only=False)).plan(capture).best
    assert alone is not None and not labelled(alone).any()


def test_the_footprint_planner_activates_only_cups_that_reach_the_surface():
    """A box's top 5 cm above the table, a footprint centred on its edge: the cups over the box are
    active, those over the table (5 cm lower than the hand's plane) are not, whatever their quality."""
    from graspctl.pipeline.msc.footprint import FootprintPlanner
    from graspctl.pipeline.msc.suction_quality import QualityMap

    planner = FootprintPlanner(load_gripper("msc4"))
    intrinsics = CameraIntrinsics(80, 80, np.array([[500.0, 0, 40], [0, 500.0, 40], [0, 0, 1]]))
    depth = np.full((80, 80), 0.5, np.float32)
    depth[:, :40] = 0.45  # the box's top, nearer the camera
    capture = Capture("box", 0, np.zeros((80, 80, 3), np.uint8), depth, intrinsics)
    rows, cols = np.mgrid[0:80, 0:80]
    points = np.stack([(cols - 40) / 500 * depth, (rows - 40) / 500 * depth, depth], axis=-1)
    normals = np.broadcast_to([0.0, 0.0, -1.0], points.shape).copy()
    quality = QualityMap(np.ones((80, 80)), normals, points, 1)
    active = np.ones(planner.layout.count, dtype=np.int64)
    placed = planner.hand_on_cups(quality, capture, 40, 40, 0.0, active, 500 / 0.45)
    assert placed is not None
    offsets = planner.layout.cup_offsets(np.zeros((1, 2)), np.zeros(1))[0]
    over_box = offsets[:, 0] * 500 / 0.45 + 40 < 40
    assert over_box.any() and (~over_box).any()
    assert (placed.active == over_box.astype(int)).all()


def _box_on_table(top: np.ndarray | None = None, noise_m: float = 0.0) -> tuple[np.ndarray, CameraIntrinsics]:
    """Depth (240, 320) from 1 m straight above a table: an 11 x 11 cm box top 10 cm above it (or the
    heights `top` (240, 320) there), with white noise of `noise_m` at the box's 0.9 m growing with
    depth squared (as the stereo sensor model's)."""
    intrinsics = CameraIntrinsics(320, 240, np.array([[300.0, 0, 160], [0, 300.0, 120], [0, 0, 1]]))
    depth = np.full((240, 320), 1.0)
    box = np.zeros((240, 320), bool)
    box[120 - 18 : 120 + 18, 160 - 18 : 160 + 18] = True  # 36 px at 300 px/m over 0.9 m: 10.8 cm
    depth[box] = 0.9 if top is None else (0.9 - top)[box]
    depth += np.random.default_rng(3).standard_normal(depth.shape) * noise_m * (depth / 0.9) ** 2
    return depth.astype(np.float32), intrinsics


# the camera of `_box_on_table` in a world whose z is up, the table at z = 0
LOOKING_DOWN = np.array([[1.0, 0, 0, 0], [0, -1, 0, 0], [0, 0, -1, 1], [0, 0, 0, 1]])


def test_suction_quality_discounts_the_sensor_noise_the_table_shows():
    """From 1 m, 2.6 mm of white noise (the stereo model's 0.8 mm x (z / 0.5 m)^2 at 0.9 m) takes a
    16-point ring about 2.4 mm RMS off its plane and makes neighbouring pixels differ by up to 13 mm:
    undiscounted, a flat box top would score exp(-(2.4 / 1.5)^2) ~ 0.08 for its seal and read as all
    edges. Measured on the table and discounted, the top's middle scores nearly as without noise (1:
    flat, level, 4-5 cm from its edges); the box's 10 cm edges still count (a cup 4 mm inside the edge keeps
    margin 4 / 20 at most), and a ridge sloping 40 degrees each way (a ring across it is
    tan 40 x 10 mm x sqrt(1/2 - 4/pi^2) = 2.6 mm RMS off its plane by itself) still scores under
    exp(-(2.6 / 1.5)^2) + a margin for the noise along most of its length (a single ring's noise can
    cancel part of the ridge's spread)."""
    from graspctl.pipeline.msc.suction_quality import QualityOptions, suction_quality

    options = QualityOptions(stride=2)
    clean, intrinsics = _box_on_table()
    noisy, _ = _box_on_table(noise_m=0.0026)
    middle = (slice(56, 65), slice(76, 85))  # the stride-2 cells 0.5-1.5 cm from the top's centre
    for depth in (clean, noisy):
        quality = suction_quality(depth, intrinsics, 0.01, LOOKING_DOWN, options).quality
        assert np.median(quality[middle]) > 0.8
        # 4 mm (1.3 px) inside the box's left edge at column 142: the cells at columns 142-143
        assert quality[50:70, 71].max() <= 0.2 + 0.05
    cols = np.arange(320)
    ridge = np.broadcast_to(0.02 - np.tan(np.radians(40)) * np.abs(cols - 160) / 300 * 0.9, (240, 320))
    peaked, _ = _box_on_table(ridge, noise_m=0.0026)
    quality = suction_quality(peaked, intrinsics, 0.01, LOOKING_DOWN, options).quality
    assert np.median(quality[55:66, 80]) < np.exp(-((2.6 / 1.5) ** 2)) + 0.1


def test_the_footprint_planner_spreads_its_hands_when_the_best_centre_has_no_depth():
    """A flat 12 cm box top with a hole at its centre (where the best footprint, its four cups on the
    top, is centred): the hands returned are `separation_m` apart, not twenty copies around the hole."""
    from graspctl.pipeline.msc.footprint import FootprintPlanner

    planner = FootprintPlanner(load_gripper("msc4"))
    depth, intrinsics = _box_on_table()
    depth[114:127, 154:167] = np.nan
    capture = Capture("holed", 0, np.full((240, 320, 3), 128, np.uint8), depth, intrinsics, LOOKING_DOWN)
    plan = planner.plan(capture)
    centres = np.array([grasp.position for grasp in plan.grasps])
    assert len(centres) >= 2
    gaps = np.linalg.norm(centres[:, None] - centres[None], axis=-1) + np.eye(len(centres))
    assert gaps.min() >= planner.options.separation_m - 0.002  # positions: hand centres on the cups' plane


def test_geometric_planner_keeps_cups_on_the_target_in_the_real_ycb_video_frame():
    capture = next(iter(open_captures(shared_data("ycb-video")).captures()))
    from graspctl.pipeline.gt_detections import detections_from_labels
    from graspctl.pipeline.msc.geometric import MscPlanner

    plan = MscPlanner(load_gripper("msc4")).plan(
        capture, detections_from_labels(capture.labels, capture.instance_mask)
    )
    assert plan.grasps
    for grasp in plan.grasps:
        target = capture.labels.by_id(grasp.object_id).instance_id
        pixels = np.rint(capture.intrinsics.project(grasp.contacts)).astype(int)
        assert (capture.instance_mask[pixels[:, 1], pixels[:, 0]] == target).all()


def test_train_command_writes_a_small_checkpoint_and_resume_continues_where_it_stopped(tmp_path):
    import shutil

    from graspctl.pipeline.msc.net.train import Progress, TrainOptions, train_msc_net

    result = run(
        "train",
        "msc",
        DEMO / "msc-bin",
        "-o",
        tmp_path / "cli.pt",
        "--mask-epochs",
        "1",
        "--grasp-epochs",
        "1",
        "-q",
    )
    assert result.returncode == 0, result.stderr
    saved = torch.load(tmp_path / "cli.pt", weights_only=False)
    assert saved["finished"] and [r["stage"] for r in saved["history"]] == ["mask", "grasp"]
    assert "optimizer" not in saved and (tmp_path / "cli.pt").stat().st_size < 20e6
    # an uninterrupted run, and one resumed from the checkpoint its first epoch left: the same weights
    options = TrainOptions(mask_epochs=2, grasp_epochs=1, device="cpu")
    gripper = load_gripper("msc4")
    whole = tmp_path / "whole.pt"

    def keep_first(record: dict) -> None:
        if record["stage"] == "mask" and record["epoch"] == 2:
            shutil.copy(whole, tmp_path / "after-one.pt")  # still the first epoch's checkpoint

    train_msc_net(DEMO / "msc-bin", whole, gripper, options, progress=Progress(on_epoch=keep_first))
    resumed = tmp_path / "resumed.pt"
    shutil.copy(tmp_path / "after-one.pt", resumed)
    shutil.copy(whole.with_name("whole.pt.samples.pt"), resumed.with_name("resumed.pt.samples.pt"))
    history = train_msc_net(DEMO / "msc-bin", resumed, gripper, options, resume=True)
    assert [(r["stage"], r["epoch"]) for r in history] == [("mask", 1), ("mask", 2), ("grasp", 1)]
    first, second = torch.load(whole, weights_only=False), torch.load(resumed, weights_only=False)
    for name, value in first["state"].items():
        assert torch.allclose(value.float(), second["state"][name].float(), atol=1e-5), name
    bad = run("train", "msc", tmp_path / "missing", "-o", tmp_path / "x.pt", "-q")
    assert bad.returncode == 2 and "dataset not found" in bad.stderr


def test_training_can_start_from_a_trained_network_and_pool_datasets(tmp_path):
    """`start_from` gives the initial weights: with no epochs the written network is the shipped one,
    weight for weight; two datasets are pooled (the demo bin twice: twice the samples)."""
    from graspctl.pipeline.msc.net.checkpoint import PACKAGED
    from graspctl.pipeline.msc.net.train import TrainOptions, _samples, train_msc_net

    gripper = load_gripper("msc4")
    out = tmp_path / "adapted.pt"
    options = TrainOptions(mask_epochs=0, grasp_epochs=0, device="cpu")
    train_msc_net(DEMO / "msc-bin", out, gripper, options, start_from=PACKAGED)
    shipped = torch.load(PACKAGED, weights_only=True)["state"]
    adapted = torch.load(out, weights_only=True)["state"]
    assert all(torch.equal(shipped[name], adapted[name]) for name in shipped)
    from graspctl.pipeline.msc.net.model import NetConfig
    from graspctl.pipeline.msc.net.train import Progress

    one = _samples([DEMO / "msc-bin"], tmp_path / "one.pt", gripper, NetConfig(), Progress())
    two = _samples(
        [DEMO / "msc-bin", DEMO / "msc-bin"], tmp_path / "two.pt", gripper, NetConfig(), Progress()
    )
    assert len(two) == 2 * len(one)


def test_msc_net_puts_no_cup_on_the_table_edge_or_the_robot_in_real_frames():
    """The real YCB-Video frame: the table's front edge, a level band below the table top, looks like a
    box's side to the network; it lies under the supporting plane, so no surface there is kept. Dex-Net's
    frames: the robot's hardware along the image's bottom edge is cut by the border, so no cup lands on
    it (the clutter's round objects take no 4-cup hand: no grasp is the right answer). Every kept
    surface's centre stands at least 1 cm above the fitted table."""
    from graspctl.pipeline.msc.net.options import NetOptions
    from graspctl.pipeline.msc.net.planner import GRID_STRIDE, NetPlanner
    from graspctl.pipeline.msc.surfaces import strided_points
    from graspctl.pipeline.segmentation import SegmentOptions, fit_table_plane

    gripper = load_gripper("msc4")
    planner = NetPlanner(gripper, NetOptions(device="cpu"))
    unfiltered = NetPlanner(gripper, NetOptions(device="cpu", above_support_m=None, border_px=0))
    capture = next(iter(open_captures(shared_data("ycb-video")).captures()))
    grid = strided_points(capture.depth, capture.intrinsics, GRID_STRIDE)
    plane = fit_table_plane(grid, np.isfinite(grid[..., 2]), capture.T_world_camera, SegmentOptions())

    def surfaces(net: NetPlanner, capture) -> list:
        import torch

        from graspctl.pipeline.msc.net.samples import network_input

        with torch.no_grad():
            (prototypes, outputs), _ = net.model(network_input(capture, net.model.config)[None])
        grid = strided_points(capture.depth, capture.intrinsics, GRID_STRIDE)
        return net.detect_surfaces(prototypes[0], [o[0] for o in outputs], capture, grid)

    heights = [float(f.surface.view.centre @ plane[:3] + plane[3]) for f in surfaces(unfiltered, capture)]
    assert min(heights) < 0  # the network proposes something beneath the table top
    kept = [float(f.surface.view.centre @ plane[:3] + plane[3]) for f in surfaces(planner, capture)]
    assert all(h >= 0.01 for h in kept) and len(kept) < len(heights)
    for capture in open_captures(shared_data("dexnet-clutter")).captures():
        for found in surfaces(planner, capture):
            mask = found.mask
            assert not (mask[:2].any() or mask[-2:].any() or mask[:, :2].any() or mask[:, -2:].any())
        foreground = capture.instance_mask > 0
        for grasp in planner.plan(capture).grasps:
            pixels = np.rint(capture.intrinsics.project(grasp.contacts)).astype(int)
            assert foreground[pixels[:, 1], pixels[:, 0]].any()


def test_msc_net_seals_on_both_real_6dof_graspnet_objects(tmp_path):
    """The 6-DoF GraspNet frames, a cheez-it box and a mustard bottle seen obliquely on a table:
    msc-net's rank-0 grasp on each seals at least one active cup on the object, judged by `evaluate`
    against the object's own published points (the bottle's face, seen at a slant, scores 0.29 as a
    surface: below the former 0.4 threshold it got no grasp)."""
    from graspctl.io.grasp_json import grasps_path, write_grasps
    from graspctl.pipeline.msc.net.options import NetOptions
    from graspctl.pipeline.msc.net.planner import NetPlanner
    from graspctl.reports.evaluate import EvaluateOptions, evaluate

    planner = NetPlanner(load_gripper("msc4"), NetOptions(device="cpu"))
    for capture in open_captures(shared_data("6dof-graspnet")).captures():
        write_grasps(grasps_path(tmp_path, capture.id), planner.plan(capture))
    (row,) = evaluate(tmp_path, shared_data("6dof-graspnet"), EvaluateOptions(figures=False)).rows
    assert row["ground_truth"] == "points" and row["n"] == 2 and row["success_rate"] == 1.0
    assert row["off_target_rate"] == 0.0


def test_networks_run_on_the_cpu_with_the_inference_threads_and_give_the_count_back() -> None:
    before = torch.get_num_threads()
    torch.set_num_threads(2)
    try:
        with inference_threads("cpu"):
            assert torch.get_num_threads() == INFERENCE_THREADS == 1
        assert torch.get_num_threads() == 2
        with pytest.raises(RuntimeError), inference_threads("cpu"):
            raise RuntimeError("a failed pass")
        assert torch.get_num_threads() == 2  # given back after a failure too
        with inference_threads("cuda"):
            assert torch.get_num_threads() == 2  # a GPU pass leaves the CPU threads alone
    finally:
        torch.set_num_threads(before)
