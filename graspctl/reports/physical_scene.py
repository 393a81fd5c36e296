"""A labelled capture as a physical scene: every labelled object a free body at its labelled pose, with
its labelled mass and a friction from its material, its collision shape convex parts of its mesh; the
table and the labelled static bodies (bin walls) fixed. The world frame is the table's (z up, its top at
z = 0, `core.transforms.table_frame`).

Collision shapes: a mesh whose volume is at least `CONVEX_SHARE` of its hull's is taken as its hull;
any other is decomposed into convex parts by CoACD, once per mesh: the parts are kept in the cache
folder (`io.cache`), keyed by the mesh's bytes and the decomposition's settings.

Friction (Coulomb coefficient against the gripper's rubber pads and cups, and the table) by material:

| material  | objects                                      | coefficient |
|-----------|----------------------------------------------|-------------|
| metal     | labelled metallic (cans, washers, scissors)  | 0.4         |
| cardboard | boxes (class names with "box")               | 0.6         |
| foam      | class names with "foam"                      | 0.9         |
| organic   | fruit (banana)                               | 0.6         |
| plastic   | everything else                              | 0.5         |

An object without a labelled mass gets its mesh's volume times its material's density.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.spatial import ConvexHull

from graspctl.core.cuboid import Cuboid
from graspctl.core.labels import ObjectLabel, SceneLabels
from graspctl.core.meshes import Mesh
from graspctl.core.transforms import table_frame
from graspctl.grippers.simulation import SimObject, StaticBox
from graspctl.io.cache import cache_folder, read_entry, write_entry
from graspctl.reports.grasp_checks import object_mesh

FRICTION = {"metal": 0.4, "cardboard": 0.6, "foam": 0.9, "organic": 0.6, "plastic": 0.5}
DENSITY_KG_M3 = {"metal": 2000.0, "cardboard": 300.0, "foam": 30.0, "organic": 900.0, "plastic": 400.0}
ORGANIC = ("banana", "apple", "orange", "lemon", "peach", "pear", "plum", "strawberry")
CONVEX_SHARE = 0.85  # a mesh filling this much of its hull is simulated as the hull
# CoACD's settings: concavity threshold, most parts, voxel resolution and search effort. Coarser ones
# (0.08, 8 parts) filled a thin-topped table twice over, enough to hold the fingers of grasps that
# touch its real surface; these fill it within about 25 % (tens of seconds per mesh, once)
DECOMPOSITION = {
    "threshold": 0.03,
    "max_convex_hull": 32,
    "preprocess_resolution": 50,
    "mcts_iterations": 60,
    "mcts_nodes": 10,
    "seed": 0,
}
CACHE_VERSION = 1


@dataclass
class PhysicalScene:
    """The objects and statics of one capture in the table's frame; `world` (4, 4) maps the capture's
    camera frame to it."""

    world: np.ndarray
    objects: list[SimObject]
    statics: list[StaticBox]
    materials: dict[str, str]


def material_of(label: ObjectLabel) -> str:
    """The object's material for the friction table (see the module's description)."""
    name = label.class_name.lower()
    if label.metallic:
        return "metal"
    if "foam" in name:
        return "foam"
    if "box" in name:
        return "cardboard"
    if any(fruit in name for fruit in ORGANIC):
        return "organic"
    return "plastic"


def physical_scene(
    labels: SceneLabels, mesh_root: Path | None, mesh_cache: dict | None = None
) -> PhysicalScene:
    """The capture's labelled objects as free bodies and its statics as fixed boxes; a ValueError when
    the labels have no table plane (nothing for the objects to stand on)."""
    if labels.table_plane is None:
        raise ValueError("the labels give no table plane")
    world = table_frame(np.asarray(labels.table_plane, dtype=float))
    cache = mesh_cache if mesh_cache is not None else {}
    objects, materials = [], {}
    for label in labels.objects:
        vertices, triangles = object_mesh(label, mesh_root, cache)
        material = material_of(label)
        mass = label.mass_kg
        if mass is None or not mass > 0:
            mass = abs(Mesh(vertices, triangles).volume) * DENSITY_KG_M3[material]
        parts = convex_parts(vertices, triangles)
        objects.append(SimObject(label.object_id, parts, world @ label.pose, float(mass), FRICTION[material]))
        materials[label.object_id] = material
    statics = []
    for static in labels.extras.get("static", []):
        cuboid = Cuboid.from_dict(static["cuboid"])
        pose = np.eye(4)
        pose[:3, :3], pose[:3, 3] = cuboid.axes, cuboid.centroid
        statics.append(StaticBox(world @ pose, tuple(float(e) for e in cuboid.extents)))
    return PhysicalScene(world, objects, statics, materials)


def convex_parts(vertices: np.ndarray, triangles: np.ndarray) -> tuple[np.ndarray, ...]:
    """The mesh (vertices (V, 3), triangles (T, 3)) as convex parts, each (P, 3) vertices in the mesh's
    frame: its hull when it is nearly convex, else CoACD's decomposition (cached on disk)."""
    vertices = np.asarray(vertices, dtype=float)
    hull = ConvexHull(vertices)
    if abs(Mesh(vertices, np.asarray(triangles)).volume) >= CONVEX_SHARE * hull.volume:
        return (vertices[hull.vertices],)
    digest = hashlib.sha256(f"{CACHE_VERSION}|{sorted(DECOMPOSITION.items())}".encode())
    digest.update(np.ascontiguousarray(vertices).tobytes())
    digest.update(np.ascontiguousarray(triangles, dtype=np.int64).tobytes())
    path = cache_folder() / "convex_parts" / f"{digest.hexdigest()[:20]}.npz"
    parts = _read_parts(path)
    if parts is None:
        parts = _decompose(vertices, np.asarray(triangles))
        _write_parts(path, parts)
    return parts


def _decompose(vertices: np.ndarray, triangles: np.ndarray) -> tuple[np.ndarray, ...]:
    import importlib

    importlib.import_module("open3d")  # before coacd: coacd's libraries, loaded first, break open3d's
    coacd = importlib.import_module("coacd")

    coacd.set_log_level("error")
    pieces = coacd.run_coacd(coacd.Mesh(vertices, triangles), **DECOMPOSITION)
    return tuple(np.asarray(piece[0], dtype=float) for piece in pieces)


def _write_parts(path: Path, parts: tuple[np.ndarray, ...]) -> None:
    write_entry(path, {"vertices": np.concatenate(parts), "counts": np.array([len(p) for p in parts])})


def _read_parts(path: Path) -> tuple[np.ndarray, ...] | None:
    """The cached parts, or None when there are none or the entry is damaged (then decomposed again)."""
    data = read_entry(path, ("vertices", "counts"))
    if data is None:
        return None
    vertices, counts = data["vertices"], data["counts"]
    if counts.sum() != len(vertices) or vertices.ndim != 2 or vertices.shape[1] != 3:
        return None
    return tuple(np.split(vertices, np.cumsum(counts)[:-1]))
