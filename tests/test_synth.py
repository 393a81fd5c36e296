"""Synthetic scenes: determinism, labels consistent with the rendering, plausible rest poses, read-back."""

from __future__ import annotations

import numpy as np
import open3d as o3d
import pytest
from scipy.spatial import ConvexHull

from graspctl.core.meshes import Mesh, box
from graspctl.core.transforms import transform_points
from graspctl.io.dataset import DatasetSource
from graspctl.io.mesh_files import read_mesh_ply
from graspctl.io.sources import open_captures, open_dataset
from graspctl.synth.generate import SynthOptions, render_scene, write_dataset
from graspctl.synth.presets import PRESETS
from graspctl.synth.render import camera_rays

SCENES = 2


@pytest.fixture(scope="module")
def datasets(tmp_path_factory) -> dict[str, DatasetSource]:
    root = tmp_path_factory.mktemp("synth")
    return {p: open_dataset(write_dataset(root / p, SynthOptions(p, count=SCENES, seed=3))) for p in PRESETS}


def _meshes(source: DatasetSource, labels) -> list[Mesh]:
    return [Mesh(*read_mesh_ply(source.mesh_path(o.mesh))).transformed(o.pose) for o in labels.objects]


def _walls(labels) -> list[Mesh]:
    from graspctl.core.cuboid import Cuboid

    walls = []
    for body in labels.extras["static"]:
        cuboid = Cuboid.from_dict(body["cuboid"])
        pose = np.eye(4)
        pose[:3, :3], pose[:3, 3] = cuboid.axes, cuboid.centroid
        walls.append(box(tuple(cuboid.extents), 0.05).transformed(pose))
    return walls


def test_every_preset_has_objects_and_the_expected_views(datasets):
    for preset, source in datasets.items():
        truths = list(source.ground_truth())
        per_scene = 3 if preset == "single-3view" else 1
        assert len(truths) == SCENES * per_scene, preset
        counts = [len(t.labels.objects) for t in truths]
        expected = {
            "tabletop": (6, 7),
            "dense": (6, 6),
            "bin": (6, 9),
            "msc-bin": (5, 12),
            "single-3view": (1, 1),
            "metallic": (5, 7),
            "double": (4, 6),
        }[preset]
        assert all(expected[0] <= c <= expected[1] for c in counts), (preset, counts)
    metallic = [o for t in datasets["metallic"].ground_truth() for o in t.labels.objects if o.metallic]
    assert len(metallic) >= 2 * SCENES


def test_msc_bin_piles_stay_near_the_bin(datasets):
    """Tall piles balance on corners (rests come from contact, not physics): msc-bin objects stand at
    most 13 cm above the 12 cm deep bin."""
    source = datasets["msc-bin"]
    for truth in source.ground_truth():
        plane = np.asarray(truth.labels.table_plane)
        for mesh in _meshes(source, truth.labels):
            assert (mesh.vertices @ plane[:3] + plane[3]).max() <= 0.12 + 0.13 + 1e-3


def test_same_seed_gives_identical_files(tmp_path):
    a = write_dataset(tmp_path / "a", SynthOptions("dense", count=2, seed=11, format="mcap"))
    b = write_dataset(tmp_path / "b", SynthOptions("dense", count=2, seed=11, format="mcap"))
    c = write_dataset(tmp_path / "c", SynthOptions("dense", count=2, seed=12, format="mcap"))
    files = sorted(p.relative_to(a) for p in a.rglob("*") if p.is_file())
    assert files == sorted(p.relative_to(b) for p in b.rglob("*") if p.is_file())
    assert all((a / f).read_bytes() == (b / f).read_bytes() for f in files)
    assert (a / "captures.mcap").read_bytes() != (c / "captures.mcap").read_bytes()


def test_instance_masks_are_the_projection_of_the_labelled_meshes(datasets):
    for preset, source in datasets.items():
        for capture in source.captures():
            meshes = _meshes(source, capture.labels)
            scene = o3d.t.geometry.RaycastingScene()
            ids = []
            for obj, mesh in zip(capture.labels.objects, meshes, strict=True):
                scene.add_triangles(mesh.vertices.astype(np.float32), mesh.triangles.astype(np.uint32))
                ids.append(obj.instance_id)
            for wall in _walls(capture.labels):
                scene.add_triangles(wall.vertices.astype(np.float32), wall.triangles.astype(np.uint32))
                ids.append(0)
            hits = scene.cast_rays(o3d.core.Tensor(camera_rays(capture.intrinsics, np.eye(4))))
            geometry = hits["geometry_ids"].numpy().astype(np.int64)
            lookup = np.array([*ids, 0])
            expected = lookup[np.where(np.isfinite(hits["t_hit"].numpy()), geometry, -1)]
            agree = (expected == capture.instance_mask).mean()
            assert agree > 0.999, (preset, capture.id, agree)


def test_cuboids_contain_their_meshes(datasets):
    for source in datasets.values():
        for truth in source.ground_truth():
            for obj, mesh in zip(truth.labels.objects, _meshes(source, truth.labels), strict=True):
                assert obj.cuboid.contains(mesh.vertices, tol=1e-6).all()
                assert obj.cuboid.volume <= 1.05 * np.prod(
                    np.ptp(transform_points(np.linalg.inv(obj.pose), mesh.vertices), axis=0)
                )


def _world(truth, source, capture_pose):
    return [m.transformed(capture_pose) for m in _meshes(source, truth.labels)]


def test_no_interpenetration_and_every_object_is_supported(datasets):
    rng = np.random.default_rng(0)
    for preset, source in datasets.items():
        poses = {c.id: c.T_world_camera for c in source.captures()}
        for truth in source.ground_truth():
            if truth.labels.extras["view"] != 0:
                continue
            pose = poses[truth.capture_id]
            world = _world(truth, source, pose)
            walls = [w.transformed(pose) for w in _walls(truth.labels)]
            samples = [m.sample_surface(3000, rng)[0] for m in world]
            for i, mesh in enumerate(world):
                others = [m for j, m in enumerate(world) if j != i] + walls
                distance = _signed_distance(others, samples[i])
                assert distance.min() > -0.001, (preset, truth.capture_id, i, distance.min())
                assert samples[i][:, 2].min() > -0.001, (preset, "below the table")
                surface = np.concatenate([samples[i], mesh.vertices])
                gap = np.minimum(_signed_distance(others, surface), surface[:, 2])
                contacts = surface[gap < 0.002]
                com = mesh.center_of_mass
                hull = ConvexHull(contacts[:, :2])
                inside = (hull.equations[:, :2] @ com[:2] + hull.equations[:, 2]).max()
                assert inside < 0, (preset, truth.capture_id, truth.labels.objects[i].class_name)


def _signed_distance(meshes: list[Mesh], points: np.ndarray) -> np.ndarray:
    if not meshes:
        return np.full(len(points), np.inf)
    scene = o3d.t.geometry.RaycastingScene()
    for mesh in meshes:
        scene.add_triangles(mesh.vertices.astype(np.float32), mesh.triangles.astype(np.uint32))
    return scene.compute_signed_distance(o3d.core.Tensor(points.astype(np.float32))).numpy()


@pytest.mark.parametrize("fmt", ["folder", "bag", "rosbag2", "mcap"])
def test_written_dataset_reads_back_with_identical_labels(tmp_path, fmt):
    options = SynthOptions("bin", count=1, seed=5, format=fmt)
    expected = render_scene(options, 0)
    source = open_captures(write_dataset(tmp_path / fmt, options))
    restored = list(source.captures())
    assert len(restored) == 1
    a, b = expected[0], restored[0]
    assert b.id == a.id and b.stamp_ns == a.stamp_ns and b.labels.to_dict() == a.labels.to_dict()
    assert np.array_equal(b.instance_mask, a.instance_mask) and np.array_equal(
        b.metallic_mask, a.metallic_mask
    )
    assert np.array_equal(b.color, a.color)
    assert np.allclose(b.T_world_camera, a.T_world_camera)


def test_labels_of_a_box_on_the_table_by_hand():
    """A parametric-only tabletop scene: box extents, table plane through every object's base."""
    options = SynthOptions("tabletop", count=1, seed=2, objects="parametric")
    capture = render_scene(options, 0)[0]
    a, b, c, d = capture.labels.table_plane
    up = np.array([a, b, c])
    assert np.linalg.norm(up) == pytest.approx(1.0)
    assert up == pytest.approx(capture.T_world_camera[2, :3])  # world z seen from the camera
    boxes = [o for o in capture.labels.objects if o.class_name.startswith("box_")]
    assert boxes
    for obj in boxes:
        heights = obj.cuboid.corners @ up + d
        assert heights.min() == pytest.approx(0.0, abs=2e-4)  # a face on the table, four corners on it
        assert np.sum(np.abs(heights) < 2e-4) == 4
        if obj.class_name == "box_small":
            assert sorted(obj.cuboid.extents) == pytest.approx([0.04, 0.05, 0.07])
            assert sorted(p.area for p in obj.patches) == pytest.approx(
                [0.002, 0.002, 0.0028, 0.0028, 0.0035, 0.0035]
            )
