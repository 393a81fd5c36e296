"""Ground truth of a rendered scene: poses, cuboids, visibility and planar patches in the camera frame."""

from __future__ import annotations

import numpy as np
from scipy.spatial import ConvexHull, QhullError

from graspctl.core.camera import CameraIntrinsics
from graspctl.core.cuboid import Cuboid
from graspctl.core.labels import ObjectLabel, PlanarPatch, SceneLabels
from graspctl.core.meshes import Mesh
from graspctl.core.transforms import invert, plane_basis, transform_points
from graspctl.synth.catalog import mesh_file_name
from graspctl.synth.placement import Layout
from graspctl.synth.render import RenderedView

MIN_PATCH_AREA_M2 = 9e-4  # a 30 mm suction cup needs about this much flat surface
VISIBLE_DEPTH_TOL_M = 0.01
VISIBILITY_SAMPLES = 400

_PATCH_CACHE: dict[int, list[tuple[np.ndarray, np.ndarray, float]]] = {}


def planar_patches(mesh: Mesh) -> list[tuple[np.ndarray, np.ndarray, float]]:
    """(normal, convex outline, area) of the flat regions of a mesh, in its own frame.

    Triangles are grouped by normal (about 5 degree bins) and plane offset (2 mm bins); groups of at
    least `MIN_PATCH_AREA_M2` are patches.
    """
    key = id(mesh)
    if key in _PATCH_CACHE:
        return _PATCH_CACHE[key]
    normals = mesh.triangle_normals
    centers = mesh.vertices[mesh.triangles].mean(axis=1)
    offsets = np.einsum("ij,ij->i", normals, centers)
    keys = np.column_stack([np.round(normals * 12), np.round(offsets / 0.002)]).astype(np.int64)
    _, group = np.unique(keys, axis=0, return_inverse=True)
    group = group.reshape(-1)
    area_of = np.bincount(group, weights=mesh.triangle_areas)
    patches = []
    for g in np.flatnonzero(area_of >= MIN_PATCH_AREA_M2):
        members = group == g
        weights = mesh.triangle_areas[members]
        normal = (normals[members] * weights[:, None]).sum(axis=0)
        normal /= np.linalg.norm(normal)
        points = mesh.vertices[np.unique(mesh.triangles[members])]
        u, v = plane_basis(normal)
        offset = float(np.average(offsets[members], weights=weights))
        try:
            hull = ConvexHull(np.column_stack([points @ u, points @ v]))
        except QhullError:
            continue
        outline = hull.points[hull.vertices]
        polygon = outline[:, :1] * u + outline[:, 1:] * v + offset * normal
        patches.append((normal, polygon, float(area_of[g])))
    _PATCH_CACHE[key] = patches
    return patches


def visible_fraction(
    mesh: Mesh,
    pose: np.ndarray,
    instance_id: int,
    view: RenderedView,
    intrinsics: CameraIntrinsics,
    rng: np.random.Generator,
) -> float:
    """Share of the surface facing the camera that the rendered view shows as this object.

    `mesh` is in the object frame and `pose` maps it into the camera frame.
    """
    points, normals = mesh.sample_surface(VISIBILITY_SAMPLES, rng)
    points, normals = transform_points(pose, points), normals @ pose[:3, :3].T
    facing = np.einsum("ij,ij->i", normals, points) < 0
    points = points[facing & (points[:, 2] > 0)]
    if len(points) == 0:
        return 0.0
    pixels = np.rint(intrinsics.project(points)).astype(int)
    inside = intrinsics.in_image(pixels)
    seen = np.zeros(len(points), bool)
    rows, cols = pixels[inside, 1], pixels[inside, 0]
    seen[inside] = (view.instances[rows, cols] == instance_id) & (
        np.abs(view.depth[rows, cols] - points[inside, 2]) < VISIBLE_DEPTH_TOL_M
    )
    return float(seen.mean())


def scene_labels(
    layout: Layout,
    T_world_camera: np.ndarray,
    view: RenderedView,
    intrinsics: CameraIntrinsics,
    rng: np.random.Generator,
    extras: dict,
) -> SceneLabels:
    T_camera_world = invert(T_world_camera)
    objects = []
    for index, placed in enumerate(layout.objects):
        cls = placed.object_class
        pose = T_camera_world @ placed.T_world_object
        patches = [
            PlanarPatch(pose[:3, :3] @ normal, transform_points(pose, polygon), area)
            for normal, polygon, area in planar_patches(cls.mesh)
        ]
        objects.append(
            ObjectLabel(
                object_id=placed.object_id,
                class_name=cls.name,
                pose=pose,
                metallic=cls.metallic,
                mesh=f"meshes/{mesh_file_name(cls.name)}",
                mass_kg=cls.mass_kg,
                cuboid=Cuboid.from_model_points(pose, cls.mesh.vertices),
                instance_id=index + 1,
                visible_fraction=visible_fraction(cls.mesh, pose, index + 1, view, intrinsics, rng),
                patches=patches,
            )
        )
    up = T_camera_world[:3, :3] @ np.array([0.0, 0.0, 1.0])
    table_plane = np.append(up, -up @ T_camera_world[:3, 3])
    static = [
        {
            "name": s.name,
            "cuboid": Cuboid.from_pose_extents(
                T_camera_world[:3, :3], transform_points(T_camera_world, s.center[None])[0], s.extents
            ).to_dict(),
        }
        for s in layout.static
        if s.name != "table"
    ]
    return SceneLabels(objects, table_plane=table_plane, extras=extras | {"static": static})
