"""Parts of the gripper-workspace-spheres planner against hand-derived answers."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from graspctl.pipeline.spheres.metrics import (
    MetricWeights,
    centroid_metric,
    encapsulation_metric,
    points_in_spheres,
    sphere_metric,
    support_metric,
    total_metric,
)
from graspctl.pipeline.spheres.orientations import grid_rotations, uniform_rotations
from graspctl.pipeline.spheres.special_ellipsoid import SpecialEllipsoids, enclosing


def test_special_ellipsoid_inside_outside_and_on_the_surface():
    se = SpecialEllipsoids.axis_aligned([[1.0, 2.0, 3.0]], [[0.1, 0.2, 0.3]])
    points = np.array([[1, 2, 3], [1.1, 2, 3], [1.0999, 2, 3], [1.1001, 2, 3], [1, 2.0, 3.31]])
    values = se.values(points, power=10)[0]
    assert values[0] == 0.0 and values[1] == pytest.approx(1.0)  # the centre, a vertex of the axes
    assert se.inside(points).tolist() == [[True, False, True, False, False]]
    corner = np.array([[1.09, 2.18, 3.27]])  # 90 % out along every axis: 3 * 0.9^10 = 1.05, outside
    assert se.values(corner)[0, 0] == pytest.approx(3 * 0.9**10)
    assert not se.inside(corner)[0, 0]
    assert se.inside(corner, power=40)[0, 0]  # a higher power comes closer to the box: 3 * 0.9^40 = 0.04
    assert se.inside(np.array([[1.08, 2.16, 3.24]]))[0, 0]  # 3 * 0.8^10 = 0.32
    turned = se.transformed(np.array([[0, -1, 0, 0], [1, 0, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1.0]]))
    # turned 90 degrees about z: the centre moves to (-2, 1, 3) and the 0.2 axis now runs along x
    assert turned.inside(np.array([[-2.15, 1.0, 3.0], [-2.0, 1.15, 3.0]]))[0].tolist() == [True, False]


def test_enclosing_ellipsoid_holds_every_point_and_no_more_than_needed():
    rng = np.random.default_rng(1)
    box = rng.uniform([-0.02, -0.05, 0.0], [0.02, 0.05, 0.08], (2000, 3))
    se = enclosing(box)
    assert se.inside(box).all()
    assert np.allclose(se.offsets[0], [0, 0, 0.04], atol=2e-3)
    assert np.all(se.semi_axes[0] <= np.array([0.02, 0.05, 0.04]) * 3 ** (1 / 10) + 1e-6)
    assert not se.inside(np.array([[0.0, 0.0, 0.095]]))[0, 0]


def test_orientation_grids_and_their_distinct_rotations():
    assert len(grid_rotations(4)) == 24  # the paper's 64 samples
    assert len(grid_rotations(18)) == 2916  # the paper's 5832 samples
    for rotations in (grid_rotations(4), uniform_rotations(100)):
        assert np.allclose(np.einsum("nij,nik->njk", rotations, rotations), np.eye(3), atol=1e-9)
        assert np.allclose(np.linalg.det(rotations), 1.0)
    assert np.allclose(uniform_rotations(5, seed=3), uniform_rotations(5, seed=3))


def test_metrics_on_a_hand_built_configuration():
    weights = MetricWeights()
    assert centroid_metric(np.array([0.0, 0.01]), weights).tolist() == pytest.approx([1e5, 1 / (0.01 + 1e-5)])
    # two fingers, two spheres each; one candidate, three object points
    centres = np.array([[[0, 0, 0], [0, 0, 1]], [[5, 0, 0], [5, 0, 1]]], dtype=float)
    radii = np.full((2, 2), 0.6)
    points = np.array([[[0, 0, 0.1], [0, 0, 0.9], [5, 0, 0.0]]])
    on_finger, spheres = points_in_spheres(centres, radii, points)
    assert on_finger.tolist() == [[2, 1]] and spheres.tolist() == [[2, 1]]
    assert sphere_metric(on_finger, spheres).tolist() == [2 * 2 + 1 * 1]
    assert support_metric(np.array([[3, 0], [3, 4], [0, 0]])).tolist() == [3 + 1, 7 + 4, 0]  # xi = i^i
    fingers = np.array([[0.05, 0, -0.04], [0.05, 0, 0.04], [0.05, 0.02, 0.05]])  # thumb low, two above
    centroids = np.array([[0.01, 0, 0.0], [0.09, 0, 0.0], [0.01, 0, 0.06]])
    assert encapsulation_metric(centroids, fingers).tolist() == [2, 1, 0]
    # the same configuration for a gripper whose fingers oppose along -y and whose palm lies towards -z:
    # opposition axes x' = z, y' = -x, z' = -y map it back onto the one above
    axes = np.array([[0.0, -1.0, 0.0], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0]])
    assert encapsulation_metric(centroids @ axes.T, fingers @ axes.T, axes).tolist() == [2, 1, 0]
    psi = np.array([[1.0, 2.0, 3.0, 2.0]])
    assert total_metric(psi, weights)[0] == pytest.approx(1000 + 2 + 3000 + 4000)


def test_hand_models_wrap_their_grippers():
    from graspctl.pipeline.spheres.hand_model import hand_model

    for name, ellipsoids, regions, fingers in (("panda", 5, 2, 2), ("allegro", 7, 4, 4)):
        model = hand_model(name)
        assert model.cloud.shape == (500, 3)
        assert len(model.ellipsoids) == ellipsoids and len(model.support) == regions  # the paper's n_e, n_sr
        assert model.sphere_centres.shape == (fingers, 10, 3)
        assert model.ellipsoids.inside(model.cloud).any(axis=0).all()  # every gripper point is wrapped
    panda, allegro = hand_model("panda"), hand_model("allegro")
    # the metric's opposition axes: the Allegro's thumb opposes along z with its palm towards -x; the
    # Panda's jaws oppose along -y (the first finger sits at +y) with the hand's base towards -z
    assert allegro.opposition_axes == pytest.approx(np.eye(3))
    assert panda.opposition_axes == pytest.approx(np.array([[0, -1, 0], [0, 0, -1], [1, 0, 0]]))
    # the hand's support regions tile its palm's face: equal quarters side by side, touching in the middle
    quarters = allegro.support
    assert np.ptp(quarters.offsets[:, 0]) < 1e-9 and np.ptp(quarters.semi_axes, axis=0) == pytest.approx(0)
    face = np.ptp(quarters.offsets[:, 1:], axis=0)
    assert face == pytest.approx(2 * quarters.semi_axes[0, 1:])
    # the jaws' support regions lie outside every ellipsoid: an object can touch them without colliding
    assert not panda.ellipsoids.inside(panda.support.offsets).any()
    assert panda.workspace_centroid[:2] == pytest.approx([0, 0], abs=2e-3)  # between the jaws
    assert abs(panda.finger_centroids[0, 1] - panda.finger_centroids[1, 1]) == pytest.approx(0.04, abs=0.004)


def test_search_puts_the_jaws_around_a_box_standing_on_a_table():
    from graspctl.pipeline.spheres.hand_model import hand_model
    from graspctl.pipeline.spheres.search import search

    rng = np.random.default_rng(0)
    box = rng.uniform([-0.025, -0.03, 0.0], [0.025, 0.03, 0.1], (4000, 3))
    surface = box[np.any(np.isclose(np.abs(box - [0, 0, 0.05]), [0.025, 0.03, 0.05], atol=0.004), axis=1)][
        :500
    ]
    table = np.array([0.0, 0.0, 1.0, 0.0])  # z = 0, up
    model = hand_model("panda")
    result = search(surface, table, model, "parallel")
    assert result.pose is not None and result.candidates == 24 * 1000
    pose = result.pose
    world_cloud = model.cloud @ pose[:3, :3].T + pose[:3, 3]
    assert world_cloud[:, 2].min() > 0  # above the table
    local = (surface - pose[:3, 3]) @ pose[:3, :3]
    assert not model.ellipsoids.inside(local).any()  # no object point inside the gripper
    closing = pose[:3, 1]  # the jaws close along the hand's y axis: across the box's 5 or 6 cm side
    assert abs(closing[2]) < 0.2
    jaws = model.finger_centroids @ pose[:3, :3].T + pose[:3, 3]
    between = (jaws[0] + jaws[1]) / 2
    assert np.linalg.norm(between[:2]) < 0.02 and 0.0 < between[2] < 0.1  # around the box, not beside it
    assert result.scores["psi2_spheres"] > 0


def test_surface_points_of_special_ellipsoids_lie_on_their_surfaces():
    rotation = Rotation.from_euler("xyz", [0.3, -0.2, 1.0]).as_matrix()
    shapes = SpecialEllipsoids(
        np.array([[0.1, 0.0, 0.2], [0.0, -0.05, 0.0]]),
        np.array([[0.02, 0.04, 0.01], [0.03, 0.03, 0.06]]),
        np.stack([rotation, np.eye(3)]),
    )
    points = shapes.surface_points(200, power=10.0)
    assert points.shape == (2, 200, 3)
    for index in range(2):
        single = SpecialEllipsoids(shapes.offsets[index], shapes.semi_axes[index], shapes.rotations[index])
        assert np.allclose(single.values(points[index], power=10.0), 1.0, atol=1e-9)


def test_hand_models_are_cached_on_disk_and_read_back_unchanged(tmp_path, monkeypatch):
    from graspctl.grippers.registry import load_gripper
    from graspctl.pipeline.spheres import hand_model as models

    monkeypatch.setenv("GRASPCTL_CACHE", str(tmp_path))
    monkeypatch.setattr(models, "_BUILT", {})
    spec = load_gripper("panda")
    built = models.hand_model_for(spec)
    files = list((tmp_path / "hand_models").glob("panda-*.npz"))
    assert len(files) == 1
    monkeypatch.setattr(models, "_BUILT", {})
    read = models.hand_model_for(spec)
    assert read is not built and read.joint_names == built.joint_names
    for field in ("cloud", "sphere_centres", "sphere_radii", "q_open", "workspace_centroid"):
        assert np.array_equal(getattr(read, field), getattr(built, field)), field
    assert np.array_equal(read.ellipsoids.semi_axes, built.ellipsoids.semi_axes)
    files[0].write_bytes(b"damaged")
    monkeypatch.setattr(models, "_BUILT", {})
    assert np.array_equal(models.hand_model_for(spec).cloud, built.cloud)  # rebuilt, not an error


def test_object_frame_lies_along_a_box_faces_where_principal_axes_do_not():
    from graspctl.pipeline.spheres.search import object_frame

    # a 5 x 5.5 x 10 cm box standing on a table, turned 30 degrees, seen without its bottom: the two
    # near-equal sides leave its principal axes wherever the partial views put them
    rng = np.random.default_rng(3)
    half = np.array([0.025, 0.0275, 0.05])
    points = rng.uniform(-half, half, (20000, 3))
    face = rng.integers(0, 5, len(points))  # 0-3 the sides, 4 the top
    axis = np.where(face < 2, 0, np.where(face < 4, 1, 2))
    sign = np.where(face % 2 == 0, 1.0, -1.0)
    sign[face == 4] = 1.0
    points[np.arange(len(points)), axis] = sign * half[axis]
    points = points[(face != 1) | (rng.random(len(points)) < 0.3)][:500]  # one side barely seen
    a = np.radians(30)
    turn = np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])
    cloud = points @ turn.T + [0.3, 0.1, 0.05]
    _, axes, box = object_frame(cloud)
    # every frame axis is within 2 degrees of one of the box's edges
    assert np.abs(axes.T @ turn).max(axis=1) == pytest.approx(np.ones(3), abs=1 - np.cos(np.radians(2)))
    assert np.sort(np.ptp(box, axis=0)) == pytest.approx(np.sort(2 * half), abs=0.002)
    assert np.linalg.det(axes) == pytest.approx(1.0)
    principal = np.linalg.svd(cloud - cloud.mean(axis=0), full_matrices=False)[2]
    assert np.abs(principal @ turn).max(axis=1).min() < np.cos(np.radians(5))  # 5 degrees off or more
    flat = np.column_stack([rng.random((50, 2)), np.zeros(50)])  # no hull: the principal axes stand in
    _, axes, _ = object_frame(flat)
    assert abs(axes[2, 2]) == pytest.approx(1.0)


def test_metric_grid_counts_agree_with_the_exact_sphere_and_region_tests():
    from graspctl.pipeline.spheres.hand_model import hand_model
    from graspctl.pipeline.spheres.metric_grid import VOXEL_M, build_metric_grid

    model = hand_model("allegro")
    grid = build_metric_grid(model, 10.0)
    rng = np.random.default_rng(5)
    low, high = grid.origin - 0.03, grid.origin + np.array(grid.shape) * VOXEL_M + 0.03  # some off the grid
    points = rng.uniform(low, high, (400, 3))
    shifts = rng.normal(0, 0.01, (150, 3))  # more than one chunk of candidates
    on_finger, spheres, regions = grid.tally(points, shifts)
    for n in (0, 70, 149):
        local = points - shifts[n]
        exact_on, exact_spheres = points_in_spheres(model.sphere_centres, model.sphere_radii, local[None])
        exact_regions = model.support.inside(local, 10.0).sum(axis=1)
        # a voxel's centre stands for its points: only those within a voxel of a surface may differ
        assert np.abs(on_finger[n] - exact_on[0]).max() <= 0.02 * len(points)
        assert np.abs(spheres[n] - exact_spheres[0]).max() <= 1
        assert np.abs(regions[n] - exact_regions).max() <= 0.01 * len(points)
    # points well inside each thin support slab (its middle, away from its rim) count in that slab alone
    support = model.support
    thin = np.argmin(support.semi_axes, axis=1)
    middles = []
    for offset, semi, axis in zip(support.offsets, support.semi_axes, thin, strict=True):
        reach = 0.7 * semi
        reach[axis] = 0.0005
        middles.append(rng.uniform(offset - reach, offset + reach, (50, 3)))
    regions = grid.tally(np.concatenate(middles), np.zeros((1, 3)))[2]
    assert regions[0].tolist() == [50] * len(support)
    far = grid.tally(points, np.array([[1.0, 1.0, 1.0], [-1.0, -1.0, -1.0]]))  # every point off the grid
    assert all(not part.any() for part in far)


@pytest.mark.parametrize("power", [2.0, 10.0])
def test_collision_query_agrees_with_the_power_sum_at_every_point(power):
    from scipy.spatial import cKDTree

    from graspctl.pipeline.spheres.search import _any_within_one

    rng = np.random.default_rng(int(power))
    points = rng.uniform(-3, 3, (40, 3))
    queries = rng.uniform(-3.5, 3.5, (4000, 3))
    sums = (np.abs(queries[:, None] - points[None]) ** power).sum(axis=2)  # (4000, 40)
    expected = (sums < 1.0).any(axis=1)
    assert 0.05 < expected.mean() < 0.95  # both answers occur
    near = np.abs(sums.min(axis=1) ** (1 / power) - 1) < 0.05
    assert near.sum() > 20  # and queries close to an ellipsoid's surface, where the cube tests cannot decide
    tree = cKDTree(points, balanced_tree=False, compact_nodes=False)
    assert np.array_equal(_any_within_one(tree, queries, power), expected)
