"""Rendering a scene with Open3D's CPU ray caster: depth, colour, instance and metallic masks, then a
RealSense-like depth noise model."""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from functools import lru_cache
from typing import Any

import numpy as np

from graspctl.core.camera import CameraIntrinsics
from graspctl.core.depth_grid import coarse_grid
from graspctl.core.meshes import Mesh
from graspctl.core.option_checks import within

LIGHT_DIRECTION = np.array([0.3, 0.2, 1.0]) / np.linalg.norm([0.3, 0.2, 1.0])
STATIC_CELL_M = 0.03  # the static bodies' random-shade cells


@dataclass(frozen=True)
class Lighting:
    """How a view is lit and textured: the light's direction (world, towards the light) and the size of
    the static bodies' texture cells."""

    direction: tuple[float, float, float] = tuple(LIGHT_DIRECTION)
    cell_m: float = STATIC_CELL_M


@dataclass(frozen=True)
class Body:
    """What the renderer needs of one body: world mesh, base colour, instance id (0 = background)."""

    mesh: Mesh
    color: tuple[int, int, int]
    instance_id: int
    metallic: bool = False
    T_body_world: np.ndarray | None = None  # for a texture fixed to the body


@dataclass
class RenderedView:
    depth: np.ndarray  # float32 metres, NaN where no surface
    color: np.ndarray  # uint8 RGB
    instances: np.ndarray  # uint16, 0 = background or static
    metallic: np.ndarray  # bool
    cos_view: np.ndarray  # float32, |cos| of the angle between the surface normal and the viewing ray
    shadowed: np.ndarray | None = None  # bool: surface the projector (baseline_m along +x) cannot see


@lru_cache(maxsize=8)
def _directions(width: int, height: int, fx: float, fy: float, cx: float, cy: float) -> np.ndarray:
    rows, cols = np.indices((height, width), dtype=np.float64)
    return np.stack([(cols - cx) / fx, (rows - cy) / fy, np.ones_like(rows)], -1)


def camera_rays(intrinsics: CameraIntrinsics, T_world_camera: np.ndarray) -> np.ndarray:
    """(H, W, 6) rays; the direction has camera-frame z = 1 so the hit distance t equals the depth.

    Pixel centres sit at integer coordinates, as in `CameraIntrinsics.project`.
    """
    i = intrinsics
    directions = _directions(i.width, i.height, i.fx, i.fy, i.cx, i.cy)
    rays = np.empty((i.height, i.width, 6), np.float32)
    rays[..., :3] = T_world_camera[:3, 3]
    rays[..., 3:] = directions @ T_world_camera[:3, :3].T
    return rays


def render(
    bodies: list[Body],
    intrinsics: CameraIntrinsics,
    T_world_camera: np.ndarray,
    baseline_m: float = 0.0,
    lighting: Lighting = Lighting(),
) -> RenderedView:
    """Ray-cast the bodies from the camera; with `baseline_m`, also which surface points a projector (or
    second imager) that far along the camera's +x cannot see: an active stereo sensor measures nothing
    there (the shadow beside every object, on the side away from the projector)."""
    import open3d as o3d

    scene = o3d.t.geometry.RaycastingScene()
    for body in bodies:
        scene.add_triangles(body.mesh.vertices.astype(np.float32), body.mesh.triangles.astype(np.uint32))
    rays = camera_rays(intrinsics, T_world_camera)
    hits = scene.cast_rays(o3d.core.Tensor(rays))
    t = hits["t_hit"].numpy()
    geometry = hits["geometry_ids"].numpy().astype(np.int64)
    normals = hits["primitive_normals"].numpy()
    hit = np.isfinite(t)
    depth = np.where(hit, t, np.nan).astype(np.float32)
    body_index = np.where(hit, geometry, -1)
    lookup_instance = np.array([b.instance_id for b in bodies] + [0], dtype=np.uint16)
    lookup_metal = np.array([b.metallic for b in bodies] + [False])
    instances = lookup_instance[body_index]
    metallic = lookup_metal[body_index]
    view = rays[..., 3:] / np.linalg.norm(rays[..., 3:], axis=-1, keepdims=True)
    cos_view = np.abs(np.einsum("hwk,hwk->hw", normals, view)).astype(np.float32)
    points = rays[..., :3] + t[..., None] * rays[..., 3:]
    color = _shade(bodies, body_index, normals, view, points, metallic, lighting)
    shadowed = _projector_shadow(scene, T_world_camera, points, hit, baseline_m) if baseline_m > 0 else None
    return RenderedView(depth, color, instances, metallic, cos_view, shadowed)


SHADOW_TOLERANCE_M = 0.002  # a projector ray ending this short of its surface point still reaches it


def _projector_shadow(
    scene: Any, T_world_camera: np.ndarray, points: np.ndarray, hit: np.ndarray, baseline_m: float
) -> np.ndarray:
    """Which hit points (H, W) a projector at `baseline_m` along the camera's +x sees only through
    another surface."""
    import open3d as o3d

    projector = T_world_camera[:3, 3] + baseline_m * T_world_camera[:3, 0]
    targets = points[hit].astype(np.float64)
    directions = targets - projector
    length = np.linalg.norm(directions, axis=1)
    rays = np.hstack([np.broadcast_to(projector, targets.shape), directions / length[:, None]]).astype(
        np.float32
    )
    t = scene.cast_rays(o3d.core.Tensor(rays))["t_hit"].numpy()
    shadowed = np.zeros(hit.shape, bool)
    shadowed[hit] = t < length - SHADOW_TOLERANCE_M
    return shadowed


def _shade(
    bodies: list[Body],
    body_index: np.ndarray,
    normals: np.ndarray,
    view: np.ndarray,
    points: np.ndarray,
    metallic: np.ndarray,
    lighting: Lighting,
) -> np.ndarray:
    """Lambert shading with an ambient term, a procedural texture per body and highlights on metal."""
    base = np.array([b.color for b in bodies] + [(25, 25, 30)], dtype=np.float32)[body_index]
    texture = np.ones(body_index.shape, np.float32)
    for index, body in enumerate(bodies):
        mask = body_index == index
        if not mask.any():
            continue
        local = points[mask]
        if body.T_body_world is not None:
            local = local @ body.T_body_world[:3, :3].T + body.T_body_world[:3, 3]
        if body.instance_id == 0:  # static bodies: 3 cm cells of random shade, features without repeats
            cells = np.floor(local[:, :2] / lighting.cell_m).astype(np.int64)
            hashed = (cells[:, 0] * 73856093) ^ (cells[:, 1] * 19349663)
            texture[mask] = 0.75 + 0.25 * ((hashed % 1024) / 1023.0)
        else:  # objects: soft stripes in their own frame
            texture[mask] = 0.88 + 0.12 * np.sin(local @ np.array([90.0, 55.0, 35.0]))
    light = np.asarray(lighting.direction, dtype=float) / np.linalg.norm(lighting.direction)
    lambert = np.clip(normals @ light, 0, 1)
    intensity = 0.35 + 0.65 * lambert
    color = base * (texture * intensity)[..., None]
    if metallic.any():
        half = light - view[metallic]
        half /= np.linalg.norm(half, axis=-1, keepdims=True)
        specular = np.clip(np.einsum("nk,nk->n", normals[metallic], half), 0, 1) ** 40
        color[metallic] += (specular * 140.0)[:, None]
    return np.clip(color, 0, 255).astype(np.uint8)


@dataclass(frozen=True)
class DepthNoise:
    """RealSense-like depth errors.

    Gaussian noise with sigma = `sigma_at_half_m` * (z / 0.5 m)^2 (stereo error grows with z squared);
    missing pixels at depth discontinuities, on dark surfaces, on metal seen head-on (specular), at
    grazing angles, and a few at random. Set `enabled` false for clean depth.

    `stereo` adds what real active-stereo and structured-light sensors do: at depth edges
    `flying_share` of the pixels that are not dropped take a depth between the near and the far
    surface (mixed pixels, floating in the air beside objects); surface the projector cannot see
    (`RenderedView.shadowed`, rendered with `baseline_m`) has no depth; and depth is quantised in
    disparity (steps of `disparity_step_px` at focal length `fx` and baseline `baseline_m`, so the step
    grows with z squared: 2.6 mm at 0.8 m for a D435).
    """

    @classmethod
    def stereo_sensor(cls) -> DepthNoise:
        return cls(stereo=True)

    enabled: bool = True
    stereo: bool = False  # the active-stereo effects below (flying pixels, projector shadow, disparity steps)
    baseline_m: float = 0.05  # projector to depth imager (the shadow) and imager baseline (the steps)
    flying_share: float = 0.5  # edge pixels given a depth between the two surfaces they straddle
    disparity_step_px: float = 0.125  # depth comes from disparity f * b / z rounded to this step
    sigma_at_half_m: float = 0.0008
    edge_jump_m: float = 0.015
    edge_drop: float = 0.6
    dark_luminance: float = 35.0
    dark_drop: float = 0.5
    specular_cos: float = 0.97
    specular_drop: float = 0.7
    grazing_cos: float = 0.15
    random_drop: float = 0.002
    # depth registered to the colour image (a RealSense's aligned depth, an Azure Kinect's transformed
    # depth): each reading of the depth sensor's coarser grid covers this many colour pixels each way,
    # repeated over them; 1: depth on the colour image's own grid
    depth_pitch_px: float = 1.0
    # real depth errors are correlated over neighbouring pixels (a stereo matcher's window, a structured
    # light decoder's neighbourhood): the Gaussian error is white noise blurred by a Gaussian of this
    # standard deviation in pixels, scaled back to `sigma_at_half_m`'s; 0: independent per pixel
    correlation_px: float = 0.0

    def __post_init__(self) -> None:
        within("depth_pitch_px", self.depth_pitch_px, 1.0, 4.0)
        within("correlation_px", self.correlation_px, 0.0, 20.0)

    def apply(self, view: RenderedView, rng: np.random.Generator, fx: float = 615.0) -> np.ndarray:
        """The measured depth (H, W) float32 of the rendered view, NaN where missing; with
        `depth_pitch_px` > 1 measured on the depth sensor's coarser grid (its mixed pixels and dropouts
        as wide as its own pixels) and registered to the view's (`coarse_grid`)."""
        if self.depth_pitch_px > 1.0:
            rows, cols = (coarse_grid(n, self.depth_pitch_px) for n in view.depth.shape)
            coarse = self._measured(
                sampled_view(view, rows.centres, cols.centres), rng, fx / self.depth_pitch_px
            )
            return coarse[np.ix_(rows.owners, cols.owners)]
        return self._measured(view, rng, fx)

    def _measured(self, view: RenderedView, rng: np.random.Generator, fx: float) -> np.ndarray:
        depth = view.depth.copy()
        if not self.enabled:
            return depth
        valid = np.isfinite(depth)
        sigma = self.sigma_at_half_m * (np.nan_to_num(depth) / 0.5) ** 2
        depth = depth + (correlated(rng.standard_normal(depth.shape), self.correlation_px) * sigma).astype(
            np.float32
        )
        filled = np.nan_to_num(view.depth, nan=10.0)
        jump = np.zeros(depth.shape, bool)
        jump[:, 1:] |= np.abs(np.diff(filled, axis=1)) > self.edge_jump_m
        jump[1:, :] |= np.abs(np.diff(filled, axis=0)) > self.edge_jump_m
        jump[:, :-1] |= jump[:, 1:].copy()
        luminance = view.color.astype(np.float32) @ np.array([0.299, 0.587, 0.114], np.float32)
        chance = np.full(depth.shape, self.random_drop, np.float32)
        chance = np.maximum(chance, jump * self.edge_drop)
        chance = np.maximum(chance, (luminance < self.dark_luminance) * self.dark_drop)
        chance = np.maximum(
            chance, (view.metallic & (view.cos_view > self.specular_cos)) * self.specular_drop
        )
        chance = np.maximum(chance, (view.cos_view < self.grazing_cos) * 1.0)
        dropped = rng.random(depth.shape) < chance
        if self.stereo:
            depth = self._stereo(depth, view, jump & ~dropped, rng, fx)
            if view.shadowed is not None:
                dropped |= view.shadowed
        depth[dropped | ~valid] = np.nan
        return depth

    def _stereo(
        self, depth: np.ndarray, view: RenderedView, edges: np.ndarray, rng: np.random.Generator, fx: float
    ) -> np.ndarray:
        """Mixed pixels at `edges` (a depth drawn between the pixel's and its farthest neighbour's) and
        disparity quantisation."""
        filled = np.nan_to_num(view.depth, nan=np.nan)
        padded = np.pad(filled, 1, mode="edge")
        neighbours = np.stack([padded[1:-1, :-2], padded[1:-1, 2:], padded[:-2, 1:-1], padded[2:, 1:-1]])
        with np.errstate(invalid="ignore"), warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN neighbourhoods
            far = np.nanmax(neighbours, axis=0)
        mixed = edges & np.isfinite(far) & np.isfinite(depth) & (rng.random(depth.shape) < self.flying_share)
        blend = rng.uniform(0.2, 0.8, depth.shape).astype(np.float32)
        depth = np.where(mixed, depth + blend * (far - depth), depth).astype(np.float32)
        if self.disparity_step_px > 0:
            scale = fx * self.baseline_m
            with np.errstate(invalid="ignore", divide="ignore"):
                disparity = np.round(scale / depth / self.disparity_step_px) * self.disparity_step_px
                depth = np.where(disparity > 0, scale / disparity, np.nan).astype(np.float32)
        return depth


def sampled_view(view: RenderedView, rows: np.ndarray, cols: np.ndarray) -> RenderedView:
    """The view at the pixels `rows` (m,) x `cols` (n,) only: what a coarser sensor sees."""
    grid = np.ix_(rows, cols)
    return RenderedView(
        view.depth[grid],
        view.color[grid],
        view.instances[grid],
        view.metallic[grid],
        view.cos_view[grid],
        None if view.shadowed is None else view.shadowed[grid],
    )


def correlated(noise: np.ndarray, scale_px: float) -> np.ndarray:
    """White noise (H, W) of unit variance blurred by a Gaussian of `scale_px` standard deviation and
    scaled back to unit variance (blurred, its standard deviation is the 1-D kernel's sum of squares,
    squared once per axis and rooted); 0: as it is."""
    if scale_px <= 0:
        return noise
    import cv2

    size = 2 * int(np.ceil(3 * scale_px)) + 1
    kernel = cv2.getGaussianKernel(size, scale_px).ravel()
    blurred = cv2.sepFilter2D(noise.astype(np.float64), -1, kernel, kernel, borderType=cv2.BORDER_REFLECT)
    return blurred / float(np.sum(kernel**2))
