"""A picture of a gripper's collision geometry (URDF links at a configuration, or its primitives)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from graspctl.grippers.kinematics import GripperKinematics, frames_below, package_dirs
from graspctl.grippers.spec import GripperSpec
from graspctl.io.atomic import save_figure_atomic


def collision_triangles(spec: GripperSpec, q: np.ndarray | None = None) -> list[np.ndarray]:
    """Triangles (T, 3, 3) per collision body in the gripper's base frame."""
    return [triangles for _, triangles in collision_bodies(spec, q)]


def collision_bodies(spec: GripperSpec, q: np.ndarray | None = None) -> list[tuple[str, np.ndarray]]:
    """(parent frame name, triangles (T, 3, 3)) per collision body in the gripper's base frame."""
    if spec.urdf is None:
        return [
            (spec.base_frame or spec.name, _primitive(c.shape, c.size, np.asarray(c.pose)))
            for c in spec.collision
        ]
    import pinocchio as pin

    kinematics = GripperKinematics(spec)
    model = kinematics.model
    geometry = pin.buildGeomFromUrdf(model, str(spec.urdf), pin.COLLISION, package_dirs=package_dirs())
    q = kinematics.neutral if q is None else q
    data, geometry_data = model.createData(), geometry.createData()
    pin.forwardKinematics(model, data, q)
    pin.updateFramePlacements(model, data)
    pin.updateGeometryPlacements(model, data, geometry, geometry_data)
    base_inv = data.oMf[model.getFrameId(spec.base_frame)].inverse()
    keep = frames_below(model, model.getFrameId(spec.base_frame))
    bodies = []
    for index, obj in enumerate(geometry.geometryObjects):
        if obj.parentFrame not in keep:
            continue
        pose = (base_inv * geometry_data.oMg[index]).homogeneous
        bodies.append((model.frames[obj.parentFrame].name, _geometry_triangles(obj, pose)))
    return [(name, b) for name, b in bodies if b is not None]


def _geometry_triangles(obj: Any, pose: np.ndarray) -> np.ndarray | None:
    import open3d as o3d

    path = obj.meshPath
    if path and Path(path).exists():
        mesh = o3d.io.read_triangle_mesh(path)
        vertices = np.asarray(mesh.vertices) * np.asarray(obj.meshScale)
        triangles = np.asarray(mesh.triangles)
        if len(triangles) > 600:
            simple = mesh.simplify_quadric_decimation(600)
            vertices, triangles = (
                np.asarray(simple.vertices) * np.asarray(obj.meshScale),
                np.asarray(simple.triangles),
            )
        world = vertices @ pose[:3, :3].T + pose[:3, 3]
        return world[triangles]
    shape = type(obj.geometry).__name__
    if shape == "Box":
        return _primitive("box", list(2 * np.asarray(obj.geometry.halfSide)), pose)
    if shape == "Cylinder":
        return _primitive("cylinder", [obj.geometry.radius, 2 * obj.geometry.halfLength], pose)
    if shape == "Sphere":
        return _primitive("sphere", [obj.geometry.radius], pose)
    return None


def _primitive(shape: str, size: list[float], pose: np.ndarray) -> np.ndarray:
    from graspctl.core import meshes

    if shape == "box":
        mesh = meshes.box((size[0], size[1], size[2]), spacing=max(size))
    elif shape == "cylinder":
        mesh = meshes.cylinder(size[0], size[1], 24)
    else:
        profile = [(size[0] * np.sin(a), -size[0] * np.cos(a)) for a in np.linspace(0, np.pi, 10)]
        mesh = meshes.revolved(np.array([(0.0, -size[0]), *profile[1:-1], (0.0, size[0])]), 16)
    return mesh.transformed(pose).vertices[mesh.triangles]


def draw(spec: GripperSpec, path: str | Path, q: np.ndarray | None = None) -> Path:
    """Three views of the collision geometry, written atomically as a PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    bodies = collision_triangles(spec, q)
    figure = plt.figure(figsize=(12, 4.2))
    every = np.concatenate([b.reshape(-1, 3) for b in bodies]) if bodies else np.zeros((1, 3))
    center, radius = every.mean(axis=0), max(np.ptp(every, axis=0).max() / 2, 0.02)
    colors = plt.cm.tab10(np.arange(len(bodies)) % 10)
    for column, (elevation, azimuth, title) in enumerate(
        ((20, -60, "perspective"), (0, 0, "side"), (90, -90, "top"))
    ):
        axes = figure.add_subplot(1, 3, column + 1, projection="3d")
        for triangles, color in zip(bodies, colors, strict=True):
            axes.add_collection3d(Poly3DCollection(triangles, facecolor=color, edgecolor="none", alpha=0.85))
        for axis, low, high in zip("xyz", center - radius, center + radius, strict=True):
            getattr(axes, f"set_{axis}lim")(low, high)
            getattr(axes, f"set_{axis}label")(f"{axis} (m)")
        axes.view_init(elevation, azimuth)
        axes.set_title(f"{spec.name}: {title}")
    return save_figure_atomic(figure, path, dpi=90)
