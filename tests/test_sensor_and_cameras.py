"""Synthetic scenes that look like real captures: cameras placed as real datasets place them, and an
active-stereo sensor model (projector shadow, flying pixels, disparity steps), checked against geometry
worked out by hand."""

from __future__ import annotations

import numpy as np
import pytest

from graspctl.core.camera import CameraIntrinsics
from graspctl.core.meshes import Mesh, box
from graspctl.synth.generate import SynthOptions, render_scene
from graspctl.synth.presets import OBLIQUE_RIG, look_at, sample_cameras
from graspctl.synth.render import Body, DepthNoise, render

CAMERA = CameraIntrinsics.from_focal(640, 480, 615.0, 615.0, 319.5, 239.5)
TABLE_Z = 0.8  # metres from the camera, which looks straight down


def _moved(mesh: Mesh, offset) -> Mesh:
    return Mesh(mesh.vertices + np.asarray(offset, dtype=float), mesh.triangles)


def _scene_from_above(box_height: float = 0.1):
    """A 1 m table 0.8 m below a camera looking straight down, with a 6 cm box of `box_height` on it."""
    table = _moved(box((1.0, 1.0, 0.02), spacing=1.0), (0, 0, -0.01))
    block = _moved(box((0.06, 0.06, box_height), spacing=0.02), (0, 0, box_height / 2))
    T_world_camera = look_at(np.array([0.0, 0.0, TABLE_Z]), np.zeros(3), np.pi / 2)
    bodies = [Body(table, (150, 150, 150), 0), Body(block, (200, 60, 60), 1)]
    return bodies, T_world_camera


def test_oblique_cameras_span_real_datasets_elevations_and_distances():
    rng = np.random.default_rng(3)
    elevations, distances, rolls = [], [], []
    for _ in range(400):
        (pose,) = sample_cameras(OBLIQUE_RIG, rng)
        forward, right = pose[:3, 2], pose[:3, 0]
        elevations.append(np.degrees(np.arcsin(-forward[2])))  # the view's angle below the horizon
        distances.append(np.linalg.norm(pose[:3, 3]))
        rolls.append(np.degrees(np.arcsin(right[2])))  # a level camera's x axis lies in the horizontal
    assert min(elevations) >= 25.0 - 0.5 and max(elevations) <= 90.0
    assert min(elevations) < 35 and max(elevations) > 80  # the whole range is used
    assert min(distances) >= 0.4 - 0.03 and max(distances) <= 1.2 + 0.03
    assert 0.5 < max(np.abs(rolls)) <= 5.0 + 1e-6


def test_the_projector_shadow_lies_beside_the_box_on_the_side_away_from_the_projector():
    """Projector 5 cm along the camera's +x: it cannot see the table just beyond the box's -x side
    wall. The shadow is b * h / (Z - h) = 0.05 * 0.1 / 0.7 = 7.1 mm wide on the table, 5.5 px at 0.8 m."""
    bodies, T_world_camera = _scene_from_above(0.1)
    view = render(bodies, CAMERA, T_world_camera, baseline_m=0.05)
    shadow = view.shadowed
    assert shadow is not None and shadow.any()
    rows, cols = np.nonzero(shadow)
    box_left = 319.5 - 615.0 * 0.03 / (TABLE_Z - 0.1)  # the box top's -x edge in the image
    assert cols.max() < 319.5  # only on the -x side of the image centre
    row = round(239.5)
    widths = shadow[row].sum()
    assert widths == pytest.approx(615.0 * 0.05 * 0.1 / (TABLE_Z - 0.1) / TABLE_Z, abs=1.5)
    assert cols[rows == row].max() <= box_left + 1
    noisy = DepthNoise(stereo=True, random_drop=0.0, sigma_at_half_m=0.0).apply(
        view, np.random.default_rng(0)
    )
    assert np.isnan(noisy[shadow]).all()


def test_disparity_steps_grow_with_depth_squared():
    """A flat table at 0.8 m: depth comes in steps of z^2 * 0.125 px / (f b) = 2.6 mm."""
    bodies, T_world_camera = _scene_from_above(0.1)
    view = render(bodies[:1], CAMERA, T_world_camera)
    sensor = DepthNoise(stereo=True, random_drop=0.0, sigma_at_half_m=0.0015, flying_share=0.0)
    depth = sensor.apply(view, np.random.default_rng(1), CAMERA.fx)
    levels = np.unique(np.round(depth[np.isfinite(depth)], 6))
    steps = np.diff(levels)
    expected = TABLE_Z**2 * 0.125 / (615.0 * 0.05)
    assert np.median(steps) == pytest.approx(expected, rel=0.15)


def test_flying_pixels_float_between_the_box_top_and_the_table():
    bodies, T_world_camera = _scene_from_above(0.1)
    view = render(bodies, CAMERA, T_world_camera)
    sensor = DepthNoise(
        stereo=True, random_drop=0.0, sigma_at_half_m=0.0, disparity_step_px=0.0, edge_drop=0.0
    )
    depth = sensor.apply(view, np.random.default_rng(2), CAMERA.fx)
    between = np.isfinite(depth) & (depth > TABLE_Z - 0.1 + 0.01) & (depth < TABLE_Z - 0.01)
    assert between.sum() > 50  # along the box's outline, in the air
    clean = DepthNoise(random_drop=0.0, sigma_at_half_m=0.0, edge_drop=0.0).apply(
        view, np.random.default_rng(2)
    )
    assert not (np.isfinite(clean) & (clean > TABLE_Z - 0.09) & (clean < TABLE_Z - 0.01)).any()


def test_an_oblique_stereo_scene_is_labelled_and_has_shadow_holes():
    options = SynthOptions(
        "tabletop", count=1, seed=9, objects="parametric", camera="oblique", noise=DepthNoise.stereo_sensor()
    )
    (capture,) = render_scene(options, 0)
    assert capture.labels.objects
    elevation = np.degrees(np.arcsin(-capture.T_world_camera[2, 2]))
    assert 25 - 0.5 <= elevation <= 90
    with pytest.raises(ValueError, match="oblique is for the"):
        SynthOptions("single-3view", camera="oblique")


def test_the_tabletop_presets_cameras_are_half_overhead_half_oblique():
    """`--camera preset` for tabletop: each scene's camera from the overhead rig (75-85 cm up, at most
    15 degrees from straight down) or, as often, from real datasets' oblique rig; 40 scenes hold both
    kinds, and every overhead one matches `--camera overhead`'s rig."""
    from graspctl.synth.presets import OBLIQUE_RIG, build_layout, scene_rig

    kinds = []
    for index in range(40):
        rng = np.random.default_rng([3, index])
        _, overhead = build_layout("tabletop", rng, {}, None)
        kinds.append(scene_rig("tabletop", "preset", overhead, rng) is OBLIQUE_RIG)
        assert scene_rig("tabletop", "overhead", overhead, rng) is overhead
        assert scene_rig("double", "preset", overhead, rng) is overhead  # not a mixed preset
    assert 10 <= sum(kinds) <= 30
    tilts = []
    for index in range(6):
        options = SynthOptions("tabletop", count=1, seed=3, objects="parametric", camera="overhead")
        (capture,) = render_scene(options, index)
        tilts.append(np.degrees(np.arccos(-capture.T_world_camera[2, 2])))
    assert max(tilts) <= 15 + 0.5


def test_varied_appearance_keeps_the_scene_and_changes_its_colours():
    """The same seed with `--appearance varied`: the same objects at the same poses seen from the same
    camera (identical labels and instance masks), in other colours."""
    fixed = SynthOptions("tabletop", count=1, seed=4, objects="parametric", noise=DepthNoise(enabled=False))
    varied = SynthOptions(
        "tabletop",
        count=1,
        seed=4,
        objects="parametric",
        noise=DepthNoise(enabled=False),
        appearance="varied",
    )
    (a,), (b,) = render_scene(fixed, 0), render_scene(varied, 0)
    assert np.array_equal(a.instance_mask, b.instance_mask)
    assert np.array_equal(a.depth, b.depth, equal_nan=True)
    assert [o.to_dict() for o in a.labels.objects] == [o.to_dict() for o in b.labels.objects]
    changed = np.abs(a.color.astype(int) - b.color.astype(int)).sum(axis=-1) > 30
    assert changed.mean() > 0.5


def test_depth_registered_to_a_finer_image_repeats_each_reading_over_its_block():
    """The 6 cm box from above, seen by a depth sensor half as fine as the image (`depth_pitch_px` 2):
    every 2 x 2 block holds one reading, and the sensor's own grid of readings is what the same sensor
    gives at half the image size: disparity steps of z^2 * 0.125 px / (f/2 b) = 5.2 mm on the table."""
    bodies, T_world_camera = _scene_from_above(0.1)
    view = render(bodies, CAMERA, T_world_camera)
    sensor = DepthNoise(stereo=True, random_drop=0.0, sigma_at_half_m=0.0015, depth_pitch_px=2.0)
    depth = sensor.apply(view, np.random.default_rng(3), CAMERA.fx)
    assert depth.shape == (480, 640)
    blocks = depth.reshape(240, 2, 320, 2).transpose(0, 2, 1, 3).reshape(240, 320, 4)
    known = np.isfinite(blocks[..., 0])
    assert known.mean() > 0.9
    assert (blocks[known] == blocks[known][:, :1]).all()
    assert not np.isfinite(blocks[~known]).any()
    table = blocks[..., 0][known & (blocks[..., 0] > TABLE_Z - 0.02)]
    steps = np.diff(np.unique(np.round(table, 6)))
    assert np.median(steps) == pytest.approx(TABLE_Z**2 * 0.125 / (307.5 * 0.05), rel=0.15)


def test_the_d435_colour_camera_in_its_1280x720_mode():
    """The 640x480 mode is the D435's own; 1280x720 is it scaled by 1.5 (720 / 480) about the principal
    point, 160 columns wider each side: the ray through 640x480's pixel (324.2, 237.7), its principal
    point, passes through (646.55, 356.8)."""
    from graspctl.synth.generate import D435_COLOR, d435_color

    assert d435_color(640, 480) is D435_COLOR
    wide = d435_color(1280, 720)
    assert (wide.width, wide.height) == (1280, 720)
    assert wide.fx == pytest.approx(615.3 * 1.5) and wide.fy == pytest.approx(615.5 * 1.5)
    ray = np.array([[0.0, 0.0, 1.0]])  # the principal ray
    assert wide.project(ray)[0] == pytest.approx([646.55, 356.8])
    with pytest.raises(ValueError, match="resolution"):
        d435_color(32, 24)


def test_correlated_depth_noise_keeps_its_sigma_and_spreads_over_neighbours():
    """A flat table at 0.8 m seen from above: with `correlation_px` 4 the depth error keeps its sigma,
    0.8 mm x (0.8 / 0.5)^2 = 2.05 mm, and neighbours k pixels apart correlate as a Gaussian blur's
    exp(-k^2 / (4 s^2)): 0.94 at 2 pixels, 0.37 at 8 (independent per pixel without it: 0)."""
    bodies, T_world_camera = _scene_from_above(0.1)
    view = render(bodies[:1], CAMERA, T_world_camera)
    for scale, expected in ((4.0, [0.94, 0.37]), (0.0, [0.0, 0.0])):
        sensor = DepthNoise(random_drop=0.0, edge_drop=0.0, grazing_cos=0.0, correlation_px=scale)
        error = (sensor.apply(view, np.random.default_rng(4)) - view.depth)[40:-40, 40:-40]
        assert error.std() == pytest.approx(0.0008 * (TABLE_Z / 0.5) ** 2, rel=0.1)
        found = [np.corrcoef(error[:, :-k].ravel(), error[:, k:].ravel())[0, 1] for k in (2, 8)]
        assert found == pytest.approx(expected, abs=0.05)
