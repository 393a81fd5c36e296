"""Planar surfaces of objects from depth inside their masks: what the multi-cup planners grasp. Each
surface carries its own viewpoint (`SurfaceView`) so that poses can be written as (u, v, theta)."""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from graspctl.core.camera import CameraIntrinsics, facing_normals
from graspctl.pipeline.msc.homography import SurfaceView


@dataclass(frozen=True)
class SurfaceOptions:
    stride: int = 2  # depth pixels used for plane fitting: every stride-th row and column
    plane_distance_m: float = 0.004  # a point within this of the plane belongs to it
    normal_agreement_deg: float = 25.0  # ... and its local normal must agree this well
    min_area_m2: float = 0.0006  # smaller planar regions cannot hold a cup with margin
    max_surfaces_per_object: int = 3
    max_tilt_deg: float = 70.0  # surfaces seen more obliquely than this are not grasped
    ransac_hypotheses: int = 96


@dataclass
class Surface:
    """One planar region of one object: its mask in the capture's image, its plane and frame."""

    object_id: str
    mask: np.ndarray
    view: SurfaceView
    points: np.ndarray  # inliers (M, 3), camera frame
    rms_m: float
    area_m2: float

    @property
    def normal(self) -> np.ndarray:
        """Outward normal (towards the camera)."""
        return -self.view.approach

    def offsets(self) -> np.ndarray:
        """Inlier points as in-plane offsets (M, 2) from the surface centre."""
        return (self.points - self.view.centre) @ self.view.rotation[:, :2]


def strided_points(depth: np.ndarray, intrinsics: CameraIntrinsics, stride: int) -> np.ndarray:
    """Camera-frame points (h, w, 3) of every stride-th pixel (NaN where depth is missing)."""
    rows, cols = np.mgrid[0 : depth.shape[0] : stride, 0 : depth.shape[1] : stride].astype(np.float32)
    z = depth[::stride, ::stride]
    return np.stack(
        [(cols - intrinsics.cx) / intrinsics.fx * z, (rows - intrinsics.cy) / intrinsics.fy * z, z], -1
    )


def pixel_normals(points: np.ndarray) -> np.ndarray:
    """Unit normals (h, w, 3) facing the camera from central differences of a point grid (NaN where a
    neighbour is missing)."""
    down = np.zeros_like(points) * np.nan
    right = np.zeros_like(points) * np.nan
    down[1:-1] = points[2:] - points[:-2]
    right[:, 1:-1] = points[:, 2:] - points[:, :-2]
    return facing_normals(right, down, points, eps=1e-12)


def fit_plane(
    points: np.ndarray, rng: np.random.Generator, options: SurfaceOptions
) -> tuple[np.ndarray, float] | None:
    """RANSAC plane (unit normal, offset) with the most points within `plane_distance_m`, refitted by
    least squares on those inliers; None for fewer than three points."""
    if len(points) < 3:
        return None
    picks = rng.integers(0, len(points), size=(options.ransac_hypotheses, 3))
    a, b, c = points[picks[:, 0]], points[picks[:, 1]], points[picks[:, 2]]
    normals = np.cross(b - a, c - a)
    length = np.linalg.norm(normals, axis=1)
    good = length > 1e-9
    if not good.any():
        return None
    normals = normals[good] / length[good, None]
    offsets = -np.einsum("ij,ij->i", normals, a[good])
    counts = (np.abs(points @ normals.T + offsets) < options.plane_distance_m).sum(axis=0)
    best = int(np.argmax(counts))
    inliers = np.abs(points @ normals[best] + offsets[best]) < options.plane_distance_m
    return refit_plane(points[inliers])


def refit_plane(points: np.ndarray) -> tuple[np.ndarray, float]:
    """Least-squares plane (unit normal facing the camera, offset) through points (M, 3)."""
    centre = points.mean(axis=0)
    normal = np.linalg.svd(points - centre, full_matrices=False)[2][2]
    if normal @ centre > 0:
        normal = -normal
    return normal, -float(normal @ centre)


def surface_frame(points: np.ndarray, normal: np.ndarray, K: np.ndarray) -> SurfaceView:
    """The surface viewpoint: centre at the inliers' centroid, x_s along their longest in-plane extent,
    z_s the approach (minus the outward normal)."""
    centre = points.mean(axis=0)
    approach = -normal
    spread = points - centre
    spread -= np.outer(spread @ approach, approach)
    axis = np.linalg.svd(spread, full_matrices=False)[2][0]
    axis -= (axis @ approach) * approach
    axis /= np.linalg.norm(axis)
    return SurfaceView(np.column_stack([axis, np.cross(approach, axis), approach]), centre, np.asarray(K))


def object_surfaces(
    object_id: str,
    object_mask: np.ndarray,
    grid: np.ndarray,
    normals: np.ndarray,
    intrinsics: CameraIntrinsics,
    options: SurfaceOptions,
    rng: np.random.Generator,
) -> list[Surface]:
    """The planar surfaces of one object, largest first: planes found one after another among the
    object's points not yet taken, each kept to its largest connected image region."""
    stride = options.stride
    small_mask = object_mask[::stride, ::stride]
    remaining = small_mask & np.isfinite(grid[..., 2]) & np.isfinite(normals[..., 0])
    cos_agree = np.cos(np.radians(options.normal_agreement_deg))
    cos_tilt = np.cos(np.radians(options.max_tilt_deg))
    surfaces: list[Surface] = []
    for _ in range(options.max_surfaces_per_object + 2):
        if len(surfaces) == options.max_surfaces_per_object or remaining.sum() < 12:
            break
        plane = fit_plane(grid[remaining], rng, options)
        if plane is None:
            break
        normal, offset = plane
        near = np.abs(grid @ normal + offset) < options.plane_distance_m
        agree = np.einsum("hwc,c->hw", np.nan_to_num(normals), normal) > cos_agree
        members = _largest_region(remaining & near & agree)
        remaining &= ~(remaining & near)
        points = grid[members]
        if len(points) < 12:
            continue
        normal, offset = refit_plane(points)
        centre = points.mean(axis=0)
        if -normal @ centre / np.linalg.norm(centre) < cos_tilt:
            continue
        area = _area(points, centre, intrinsics, stride, normal)
        if area < options.min_area_m2:
            continue
        view = surface_frame(points, normal, intrinsics.K)
        # depth noise leaves pinholes in the inliers; the surface itself has none
        closed = cv2.morphologyEx(members.astype(np.uint8), cv2.MORPH_CLOSE, np.ones((5, 5), np.uint8))
        full = cv2.resize(closed, object_mask.shape[::-1], interpolation=cv2.INTER_NEAREST)
        rms = float(np.sqrt(np.mean((points @ normal + offset) ** 2)))
        surfaces.append(Surface(object_id, full.astype(bool) & object_mask, view, points, rms, area))
    return sorted(surfaces, key=lambda s: -s.area_m2)


def surface_from_mask(
    object_id: str, mask: np.ndarray, grid: np.ndarray, intrinsics: CameraIntrinsics, stride: int
) -> Surface | None:
    """A surface for a given mask (a predicted one): its plane fitted to the depth inside it (`grid`, the
    capture's `strided_points` at `stride`), with the points furthest from a first fit trimmed; None
    when the mask holds too little depth."""
    points = grid[mask[::stride, ::stride] & np.isfinite(grid[..., 2])]
    if len(points) < 12:
        return None
    normal, offset = refit_plane(points)
    residual = np.abs(points @ normal + offset)
    kept = points[residual <= np.quantile(residual, 0.8)]
    if len(kept) >= 12:
        points = kept
        normal, offset = refit_plane(points)
    centre = points.mean(axis=0)
    rms = float(np.sqrt(np.mean((points @ normal + offset) ** 2)))
    area = _area(points, centre, intrinsics, stride, normal)
    return Surface(object_id, mask, surface_frame(points, normal, intrinsics.K), points, rms, area)


def _largest_region(members: np.ndarray) -> np.ndarray:
    count, labels = cv2.connectedComponents(members.astype(np.uint8), connectivity=8)
    if count <= 2:
        return members
    sizes = np.bincount(labels.ravel())
    sizes[0] = 0
    return labels == int(np.argmax(sizes))


def _area(
    points: np.ndarray, centre: np.ndarray, intrinsics: CameraIntrinsics, stride: int, normal: np.ndarray
) -> float:
    """Surface area covered by sampled pixels: each covers (stride z / f)^2, foreshortened by the tilt."""
    z = points[:, 2]
    per_pixel = (stride * z / intrinsics.fx) * (stride * z / intrinsics.fy)
    view = centre / np.linalg.norm(centre)
    return float(per_pixel.sum() / max(abs(normal @ view), 0.2))


def view_at(point: np.ndarray, normal: np.ndarray, axis_hint: np.ndarray, K: np.ndarray) -> SurfaceView:
    """A surface viewpoint at one point with an outward normal, x_s along `axis_hint` made tangent."""
    approach = -np.asarray(normal, dtype=float) / np.linalg.norm(normal)
    axis = np.asarray(axis_hint, dtype=float) - (np.asarray(axis_hint) @ approach) * approach
    if np.linalg.norm(axis) < 1e-6:
        axis = np.array([1.0, 0.0, 0.0]) - approach[0] * approach
    axis /= np.linalg.norm(axis)
    return SurfaceView(
        np.column_stack([axis, np.cross(approach, axis), approach]), np.asarray(point, float), K
    )


def up_in_camera(T_world_camera: np.ndarray | None) -> np.ndarray:
    """World up in the camera frame when the capture knows its pose, else towards the camera (-z)."""
    if T_world_camera is not None:
        return np.asarray(T_world_camera)[2, :3]
    return np.array([0.0, 0.0, -1.0])
