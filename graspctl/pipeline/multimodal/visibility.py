"""Which part of each detected object the camera actually sees (section III-B, eq. 2).

The object's CAD model (or its cuboid when no model is given) is ray cast at the detected pose inside
the object's image window; a projected pixel is visible when the measured depth agrees with the
rendered depth. Models stay in their own frame and the rays are moved instead, so each model's ray
casting structure is built once per run.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from graspctl.core.camera import CameraIntrinsics
from graspctl.core.detection import Detection
from graspctl.core.meshes import box
from graspctl.io.mesh_files import read_mesh

WINDOW_PAD_PX = 3


@dataclass
class ObjectView:
    """One object inside its image window (rows r0:r1, columns c0:c1).

    `points` are the measured camera-frame points (NaN without depth); `projected` and `rendered` the
    model's silhouette and depth; `visible` the projected pixels the measurement confirms;
    `silhouette` the pixels that belong to the object as far as the measurement shows (visible, or
    inside the cuboid for cuboid-only detections), used to refine widths.
    """

    window: tuple[int, int, int, int]
    points: np.ndarray
    projected: np.ndarray
    rendered: np.ndarray
    visible: np.ndarray
    silhouette: np.ndarray

    @property
    def fraction(self) -> float:
        """Eq. (2): visible pixels over projected pixels."""
        projected = int(self.projected.sum())
        return float(self.visible.sum()) / projected if projected else 0.0

    def lookup(self, mask: np.ndarray, pixels: np.ndarray) -> np.ndarray:
        """`mask` (window-sized) at integer image pixels (N, 2) as (column, row); False outside."""
        r0, r1, c0, c1 = self.window
        cols, rows = pixels[..., 0], pixels[..., 1]
        inside = (rows >= r0) & (rows < r1) & (cols >= c0) & (cols < c1)
        out = np.zeros(pixels.shape[:-1], bool)
        out[inside] = mask[rows[inside] - r0, cols[inside] - c0]
        return out


class ModelScenes:
    """Ray-casting scenes of object models in their own frames, built on first use."""

    def __init__(self, mesh_root: Path | None = None) -> None:
        self.mesh_root = mesh_root
        self._scenes: dict[str, Any] = {}
        self._vertices: dict[str, np.ndarray] = {}

    def _path(self, detection: Detection) -> Path:
        if detection.mesh is None:
            raise ValueError(f"detection {detection.object_id} names no mesh")
        path = Path(detection.mesh)
        if not path.is_absolute() and self.mesh_root is not None:
            path = self.mesh_root / path
        return path

    def model_points(self, detection: Detection) -> np.ndarray | None:
        """The model's vertices in the camera frame, or None for cuboid-only detections."""
        if detection.mesh is None or detection.pose is None:
            return None
        self.model(detection)
        pose = np.asarray(detection.pose, dtype=float)
        return self._vertices[str(self._path(detection))] @ pose[:3, :3].T + pose[:3, 3]

    def model(self, detection: Detection) -> tuple[Any, np.ndarray]:
        """The scene of the detection's model and the model-to-camera transform."""
        if detection.mesh is not None and detection.pose is not None:
            key = str(self._path(detection))
            if key not in self._scenes:
                vertices, triangles = read_mesh(key)
                self._scenes[key] = _scene(vertices, triangles)
                self._vertices[key] = vertices
            return self._scenes[key], np.asarray(detection.pose, dtype=float)
        cuboid = detection.cuboid
        extents = np.round(cuboid.extents, 5)
        key = f"cuboid:{extents.tolist()}"
        if key not in self._scenes:
            mesh = box(tuple(extents), spacing=1.0)
            self._scenes[key] = _scene(mesh.vertices, mesh.triangles)
        pose = np.eye(4)
        pose[:3, :3], pose[:3, 3] = cuboid.axes, cuboid.centroid
        return self._scenes[key], pose


def _scene(vertices: np.ndarray, triangles: np.ndarray) -> Any:
    import open3d as o3d

    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(vertices.astype(np.float32), triangles.astype(np.uint32))
    return scene


def image_window(detection: Detection, intrinsics: CameraIntrinsics) -> tuple[int, int, int, int]:
    corners = detection.cuboid.corners
    if np.any(corners[:, 2] <= 1e-3):
        return 0, intrinsics.height, 0, intrinsics.width
    pixels = intrinsics.project(corners)
    c0, r0 = np.floor(pixels.min(axis=0)).astype(int) - WINDOW_PAD_PX
    c1, r1 = np.ceil(pixels.max(axis=0)).astype(int) + WINDOW_PAD_PX + 1
    return (
        int(np.clip(r0, 0, intrinsics.height)),
        int(np.clip(r1, 0, intrinsics.height)),
        int(np.clip(c0, 0, intrinsics.width)),
        int(np.clip(c1, 0, intrinsics.width)),
    )


def object_view(
    detection: Detection,
    points: np.ndarray,
    intrinsics: CameraIntrinsics,
    scenes: ModelScenes,
    tolerance_m: float,
    inflate_m: float = 0.005,
) -> ObjectView:
    """Render the detection's model in its window and compare with the measured points (H, W, 3)."""
    import open3d as o3d

    r0, r1, c0, c1 = image_window(detection, intrinsics)
    measured = points[r0:r1, c0:c1]
    shape = measured.shape[:2]
    if r1 <= r0 or c1 <= c0:
        empty = np.zeros(shape, bool)
        return ObjectView((r0, r1, c0, c1), measured, empty, np.full(shape, np.nan), empty, empty)
    scene, pose = scenes.model(detection)
    rows, cols = np.mgrid[r0:r1, c0:c1]
    directions = np.stack(
        [(cols - intrinsics.cx) / intrinsics.fx, (rows - intrinsics.cy) / intrinsics.fy, np.ones(shape)], -1
    )
    rotation, translation = pose[:3, :3], pose[:3, 3]
    rays = np.empty((*shape, 6), np.float32)
    rays[..., :3] = -rotation.T @ translation  # camera origin in the model frame
    rays[..., 3:] = directions @ rotation  # R^T d for each ray; z = 1 keeps t equal to the depth
    t = scene.cast_rays(o3d.core.Tensor(rays))["t_hit"].numpy()
    projected = np.isfinite(t)
    rendered = np.where(projected, t, np.nan)
    depth = measured[..., 2]
    with np.errstate(invalid="ignore"):
        agrees = projected & (np.abs(depth - rendered) < tolerance_m)
    inside = _inside_cuboid(detection, measured, inflate_m)
    cuboid_only = detection.mesh is None or detection.pose is None
    visible = projected & inside if cuboid_only else agrees
    if detection.mask is not None:
        mask = np.asarray(detection.mask, bool)[r0:r1, c0:c1]
        visible &= mask
        silhouette = mask
    else:
        silhouette = visible if cuboid_only else projected
    return ObjectView((r0, r1, c0, c1), measured, projected, rendered, visible, silhouette)


def _inside_cuboid(detection: Detection, points: np.ndarray, inflate_m: float) -> np.ndarray:
    cuboid = detection.cuboid
    local = (points - cuboid.centroid) @ cuboid.axes
    with np.errstate(invalid="ignore"):
        return np.all(np.abs(local) <= cuboid.extents / 2 + inflate_m, axis=-1)
