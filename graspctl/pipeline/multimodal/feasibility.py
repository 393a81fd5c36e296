"""Feasibility tests on the depth image (section III-B): room for the fingertips beside the object,
a suction cup that fits inside the visible silhouette, and a surface flat enough to seal."""

from __future__ import annotations

from functools import lru_cache
from typing import NamedTuple

import cv2
import numpy as np

from graspctl.core.camera import CameraIntrinsics
from graspctl.core.cuboid import Cuboid
from graspctl.pipeline.multimodal.visibility import ObjectView

RECTANGLE_GRID = 6  # samples per rectangle side: the rectangle's pixels, sampled evenly
MIN_KNOWN_SHARE = 0.5  # below this share of valid depth the test cannot tell, and fails
EDGE_PX = 2  # pixels at a face's edge in the image that may belong to what lies behind it
SIDE_RING_POINTS = 8  # samples around a sideways tool's outline
SIDE_PATH_STEPS = 10  # steps along its way in
CUP_FIT_RINGS = 4  # rings of the disc sampled for the cup-inside-the-face test (12, 24, 36, 48 points)
HOLE_FILL_PX = 15  # a missing pixel takes the nearest surface in a window this wide (`holes_closed`)


class Seal(NamedTuple):
    """The seal test's verdicts `ok` (n,) bool and each rim's lift off the fitted surface (n,) float."""

    ok: np.ndarray
    rim_lift_m: np.ndarray


def measured_at(points: np.ndarray, intrinsics: CameraIntrinsics, where: np.ndarray) -> np.ndarray:
    """Measured camera-frame points (..., 3) at the pixels the 3-D points `where` (..., 3) project to;
    NaN outside the image or without depth."""
    flat = where.reshape(-1, 3)
    with np.errstate(invalid="ignore", divide="ignore"):
        pixels = np.rint(intrinsics.project(flat))
    cols, rows = pixels[:, 0], pixels[:, 1]
    inside = (
        (flat[:, 2] > 0) & (cols >= 0) & (cols < intrinsics.width) & (rows >= 0) & (rows < intrinsics.height)
    )
    out = np.full(flat.shape, np.nan)
    out[inside] = points[rows[inside].astype(int), cols[inside].astype(int)]
    return out.reshape(where.shape)


def holes_closed(depth: np.ndarray) -> np.ndarray:
    """Depth with each missing pixel given the nearest surface of its `HOLE_FILL_PX` neighbourhood (a
    min filter; `_in_own_shadow` allows for how far that reaches).

    Sensors drop pixels at depth edges, which is where the fingertips go; for the free-space test a
    missing pixel beside an object is taken as that object, never as free space."""
    known = np.isfinite(depth)
    # the border replicates the image: OpenCV's default border for erode is the float maximum, which
    # would give a hole at the image's edge a finite depth of 3e38 m (free space) instead of none
    nearest = cv2.erode(
        np.where(known, depth, np.inf).astype(np.float32),
        np.ones((HOLE_FILL_PX, HOLE_FILL_PX), np.uint8),
        borderType=cv2.BORDER_REPLICATE,
    )
    return np.where(known, depth, np.where(np.isfinite(nearest), nearest, np.nan)).astype(np.float32)


def fingertip_space(
    surface: np.ndarray,
    rotations: np.ndarray,
    half_spans: np.ndarray,
    affordance_depth: np.ndarray,
    fingertip_size_m: tuple[float, float],
    points: np.ndarray,
    intrinsics: CameraIntrinsics,
    margin_m: float = 0.005,
    free_share: float = 0.7,
    clearance_m: float = 0.003,
    descent_m: float = 0.0,
    descent_free_share: float = 0.95,
    hidden_by: Cuboid | None = None,
    shadow_tolerance_m: float = 0.01,
) -> np.ndarray:
    """Whether both fingertips can descend `affordance_depth` below the face at each candidate.

    Each fingertip is a rectangle `margin_m` larger than the fingertip (length along the axis,
    thickness along the binormal), centred `half_spans` from the candidate's surface point along
    -/+ binormal, put at the affordance depth. A sample of that rectangle is free when the camera sees
    past it: the measured depth on its pixel lies at least `clearance_m` behind it. For a camera looking
    down the approach this is the paper's test (the surface under the rectangle lies deeper than the
    face by more than d_aff); for an oblique camera it does not mistake the object's own side face,
    seen past the fingertip, for an obstacle.

    A fingertip is feasible when at least `free_share` of its samples with depth are free (the paper's
    70 %), and `descent_free_share` of those inside the fingertip itself: the border absorbs noise,
    but the fingertip must not land on anything. With `descent_m` the rectangle at the face's level
    and up to that far above it along the approach must be free to `descent_free_share` as well: the
    way down, where a tilted approach passes over neighbours. Samples out of the camera's view do not
    count against the way down; neighbours and bin walls are the obstacles.

    `hidden_by` is the target's own cuboid: a sample the camera cannot see because the target itself
    stands in front of it (the measured point in front of it lies within `shadow_tolerance_m` of that
    cuboid) is taken as free, unless it lies inside the cuboid. Every object seen from the side hides
    the space behind it, where the far fingertip goes; anything else hiding a sample (a neighbour, a
    wall, a hole in the depth beside another object) still counts as occupied.

    surface : (n, 3) float, rotations : (n, 3, 3) float, half_spans, affordance_depth : (n,) float,
    points : (H, W, 3) float camera-frame points; returns (n,) bool.
    """
    n = len(surface)
    if n == 0:
        return np.zeros(0, bool)
    axis, binormal, approach = rotations[:, :, 0], rotations[:, :, 1], rotations[:, :, 2]
    grid = (np.arange(RECTANGLE_GRID) + 0.5) / RECTANGLE_GRID - 0.5
    mesh_u, mesh_v = np.meshgrid(
        grid * (fingertip_size_m[0] + margin_m), grid * (fingertip_size_m[1] + margin_m)
    )
    gu, gv = mesh_u.ravel(), mesh_v.ravel()
    core = (np.abs(gu) <= fingertip_size_m[0] / 2) & (np.abs(gv) <= fingertip_size_m[1] / 2)
    # heights above the face: the fingertip's lowest point (the paper's test), then the way down
    levels = [-affordance_depth] + [np.full(n, h) for h in np.linspace(0.0, descent_m, 8) if descent_m > 0]
    heights = np.stack(levels)  # (levels, n)
    ok = np.ones(n, bool)
    for side in (-1.0, 1.0):
        centre = surface + side * half_spans[:, None] * binormal
        rectangle = (
            centre[:, None] + gu[None, :, None] * axis[:, None] + gv[None, :, None] * binormal[:, None]
        )
        samples = rectangle[None] - heights[:, :, None, None] * approach[None, :, None]  # (levels, n, s, 3)
        occluders = measured_at(points, intrinsics, samples)
        measured = occluders[..., 2]
        known = np.isfinite(measured)
        with np.errstate(invalid="ignore"):
            free = known & (measured >= samples[..., 2] + clearance_m)
        if hidden_by is not None:
            free |= _in_own_shadow(
                hidden_by, samples, occluders, known & ~free, shadow_tolerance_m, intrinsics.fx
            )
        count = known.sum(axis=2)
        seen = count >= MIN_KNOWN_SHARE * samples.shape[2]
        landing = free[0].sum(axis=1) >= free_share * np.maximum(count[0], 1)
        landing &= free[0][:, core].sum(axis=1) >= descent_free_share * np.maximum(
            known[0][:, core].sum(axis=1), 1
        )
        ok &= seen[0] & landing
        # the way down: levels out of the camera's view are not held against it
        way = free[1:].sum(axis=2) >= descent_free_share * np.maximum(count[1:], 1)
        ok &= np.all(~seen[1:] | way, axis=0)
    return ok


def squared_to_surface(
    surface: np.ndarray,
    rotations: np.ndarray,
    cup_radius_m: float,
    points: np.ndarray,
    intrinsics: CameraIntrinsics,
    max_turn_rad: float,
) -> np.ndarray:
    """Each cup frame turned so that its approach meets the measured surface under the cup's disc
    squarely (against the normal of the plane fitted to it), where that takes at most `max_turn_rad`
    and the disc is half measured; the others unchanged. A tool that comes in sideways meets a curved
    side (a bottle's) where the cuboid's face only touches it.

    surface : (n, 3) float, rotations : (n, 3, 3) float, points : (H, W, 3) float;
    returns (n, 3, 3) float.
    """
    out = np.array(rotations, dtype=float, copy=True)
    if len(surface) == 0:
        return out
    axis, binormal, approach = out[:, :, 0], out[:, :, 1], out[:, :, 2]
    disc = _disc_pattern() * cup_radius_m
    samples = surface[:, None] + disc[None, :, :1] * axis[:, None] + disc[None, :, 1:] * binormal[:, None]
    measured = measured_at(points, intrinsics, samples)
    for k in range(len(surface)):
        known = measured[k][np.isfinite(measured[k]).all(axis=1)]
        if len(known) < MIN_KNOWN_SHARE * len(disc):
            continue
        normal = np.linalg.svd(known - known.mean(axis=0), full_matrices=False)[2][2]
        new_approach = -normal if normal @ approach[k] < 0 else normal
        if np.arccos(np.clip(new_approach @ approach[k], -1, 1)) > max_turn_rad:
            continue
        new_axis = axis[k] - (axis[k] @ new_approach) * new_approach
        new_axis /= np.linalg.norm(new_axis)
        out[k] = np.column_stack([new_axis, np.cross(new_approach, new_axis), new_approach])
    return out


def side_path_free(
    surface: np.ndarray,
    rotations: np.ndarray,
    tool_radius_m: float,
    floor: np.ndarray,
    up: np.ndarray,
    points: np.ndarray,
    intrinsics: CameraIntrinsics,
    clearance_m: float,
    length_m: float,
    free_share: float = 0.95,
) -> np.ndarray:
    """Whether a suction tool coming in sideways has room: the tool's outline (its axis and a ring of
    `tool_radius_m` around it), from `clearance_m` to `length_m` back along the approach, stays
    `clearance_m` above the object's support (`floor`, a point on the plane it stands on) and the camera
    sees past at least `free_share` of it at every step (the measured depth on a sample's pixel lies
    `clearance_m` behind it). Inside the image, a sample without depth is not free: the tool comes
    in from the side the camera looks at, so what the camera cannot see there is in a shadow. Steps
    mostly out of the image are not held against the way in (as for the fingertips' way down), but
    the first step, where the cup meets the surface, must be seen.

    surface : (n, 3) float, rotations : (n, 3, 3) float, floor, up : (3,) float,
    points : (H, W, 3) float camera-frame points; returns (n,) bool.
    """
    n = len(surface)
    if n == 0:
        return np.zeros(0, bool)
    axis, binormal, approach = rotations[:, :, 0], rotations[:, :, 1], rotations[:, :, 2]
    angles = np.arange(SIDE_RING_POINTS) * 2 * np.pi / SIDE_RING_POINTS
    ring = np.concatenate([[0.0], np.full(SIDE_RING_POINTS, tool_radius_m)])
    cos, sin = np.concatenate([[0.0], np.cos(angles)]), np.concatenate([[0.0], np.sin(angles)])
    outline = (
        surface[:, None]
        + (ring * cos)[None, :, None] * axis[:, None]
        + (ring * sin)[None, :, None] * binormal[:, None]
    )
    steps = np.linspace(clearance_m, length_m, SIDE_PATH_STEPS)
    samples = outline[None] - steps[:, None, None, None] * approach[None, :, None]  # (steps, n, s, 3)
    above = ((samples - floor) @ up >= clearance_m).all(axis=(0, 2))
    measured = measured_at(points, intrinsics, samples)[..., 2]
    flat = samples.reshape(-1, 3)
    with np.errstate(invalid="ignore", divide="ignore"):
        pixels = np.nan_to_num(np.rint(intrinsics.project(flat)), nan=-1, posinf=-1, neginf=-1).astype(int)
        inside = ((flat[:, 2] > 0) & intrinsics.in_image(pixels)).reshape(samples.shape[:-1])
        free = inside & np.isfinite(measured) & (measured >= samples[..., 2] + clearance_m)
    count = inside.sum(axis=2)
    seen = count >= MIN_KNOWN_SHARE * samples.shape[2]
    clear = (~seen | (free.sum(axis=2) >= free_share * count)).all(axis=0) & seen[0]
    return np.asarray(above & clear)


def _rim_spread(a: np.ndarray, b: np.ndarray, c: np.ndarray, radius_m: float) -> np.ndarray:
    """The spread (max - min) around a circle of `radius_m` of the quadratic a x^2 + b x y + c y^2 about
    the circle's best plane (n,): r^2 * sqrt((a - c)^2 + b^2). On the circle the quadratic is
    r^2 / 2 * ((a + c) + (a - c) cos 2t + b sin 2t); the plane takes the constant, and the rest swings
    by twice its amplitude. (It is r^2 times the difference of the two principal bendings: zero on a
    dome, whose rim is a level circle.)"""
    return np.asarray(radius_m**2 * np.hypot(a - c, b))


def _in_own_shadow(
    body: Cuboid,
    samples: np.ndarray,
    occluders: np.ndarray,
    hidden: np.ndarray,
    tolerance_m: float,
    focal_px: float,
) -> np.ndarray:
    """Of the `hidden` samples (..., 3), those whose occluder (the measured point in front, same shape)
    lies on `body` while the sample itself lies outside it. On the body means within `tolerance_m` of
    its cuboid, or within the reach of a filled hole at the occluder's depth (half of `HOLE_FILL_PX`,
    at `focal_px`) when that is more: a hole beside the body (its projector shadow) took the depth of
    the body's nearest pixel up to that far across the image, and stands that far beside it."""
    out = np.zeros(hidden.shape, bool)
    if hidden.any():
        points = occluders[hidden]
        reach = np.maximum(tolerance_m, (HOLE_FILL_PX // 2) * points[:, 2] / focal_px)
        out[hidden] = body.contains(points, tol=reach[:, None]) & ~body.contains(samples[hidden])
    return out


def face_region(view: ObjectView, center: np.ndarray, normal: np.ndarray, band_m: float) -> np.ndarray:
    """The visible pixels on the plane of a face (within `band_m`), with pinholes of missing depth
    closed: where a cup can sit. A bottle's neck top, not its shoulders below. The plane is refitted to
    the points found on it, so a surface a few degrees off the detected cuboid still counts whole."""
    with np.errstate(invalid="ignore"):
        on_plane = view.visible & (np.abs((view.points - center) @ normal) < band_m)
        members = view.points[on_plane]
        if len(members) >= 10:
            middle = members.mean(axis=0)
            fitted = np.linalg.svd(members - middle, full_matrices=False)[2][2]
            if abs(fitted @ normal) > np.cos(np.radians(20)):  # the same face, slightly tilted
                on_plane = view.visible & (np.abs((view.points - middle) @ fitted) < band_m)
    closed = cv2.morphologyEx(on_plane.astype(np.uint8), cv2.MORPH_CLOSE, np.ones((7, 7), np.uint8))
    return closed.astype(bool) & view.projected


def cup_fits(
    view: ObjectView,
    region: np.ndarray,
    surface: np.ndarray,
    rotations: np.ndarray,
    radius_m: float,
    intrinsics: CameraIntrinsics,
) -> np.ndarray:
    """The cup's disc of `radius_m`, laid on the face plane (spanned by each candidate's axis and
    binormal) at its surface point, lies inside `region` (a window-sized mask) wherever it projects.

    Sampling the disc in space rather than a circle in the image keeps the test true for an oblique
    camera, which sees a level top foreshortened into a thin band. The region loses `EDGE_PX` pixels
    all round first: its outermost pixels mix the face with what lies behind its edge.

    surface : (n, 3) float, rotations : (n, 3, 3) float; returns (n,) bool.
    """
    n = len(surface)
    if n == 0:
        return np.zeros(0, bool)
    # a face's outermost pixels mix it with what lies behind its edge (flying pixels): not a place for the rim
    size = 2 * EDGE_PX + 1
    region = cv2.erode(region.astype(np.uint8), np.ones((size, size), np.uint8)).astype(bool)
    disc = _disc_pattern(rings=CUP_FIT_RINGS, per_ring=12) * radius_m
    axis, binormal = rotations[:, :, 0], rotations[:, :, 1]
    samples = surface[:, None] + disc[None, :, :1] * axis[:, None] + disc[None, :, 1:] * binormal[:, None]
    with np.errstate(invalid="ignore", divide="ignore"):
        pixels = np.rint(intrinsics.project(samples.reshape(-1, 3)))
    pixels = np.nan_to_num(pixels, nan=-1, posinf=-1, neginf=-1).astype(int)
    return np.asarray(view.lookup(region, pixels).reshape(n, len(disc)).all(axis=1))


def _lookup_values(view: ObjectView, values: np.ndarray, pixels: np.ndarray) -> np.ndarray:
    r0, r1, c0, c1 = view.window
    cols, rows = pixels[:, 0], pixels[:, 1]
    inside = (rows >= r0) & (rows < r1) & (cols >= c0) & (cols < c1)
    out = np.zeros(len(pixels))
    out[inside] = values[rows[inside] - r0, cols[inside] - c0]
    return out


@lru_cache(maxsize=4)
def _disc_pattern(rings: int = 3, per_ring: int = 8) -> np.ndarray:
    """Unit-disc sample offsets (S, 2): the centre and `rings` rings of 8, 16, 24... points."""
    offsets = [(0.0, 0.0)]
    for ring in range(1, rings + 1):
        angles = np.arange(per_ring * ring) * 2 * np.pi / (per_ring * ring)
        offsets += [(ring / rings * np.cos(a), ring / rings * np.sin(a)) for a in angles]
    return np.array(offsets)


def seal_surface(
    surface: np.ndarray,
    rotations: np.ndarray,
    cup_radius_m: float,
    points: np.ndarray,
    intrinsics: CameraIntrinsics,
    max_gap_m: float,
    max_tilt_rad: float,
    max_roughness_m: float,
) -> Seal:
    """Whether the measured surface under the cup is flat enough to seal, and the rim's lift.

    A quadratic height field is fitted (least squares over the cup's disc) in the cup's frame; the cup
    seals when its bending lifts the rim by at most `max_gap_m`, its slope is within `max_tilt_rad` of
    the approach, and the residual (noise, edges) stays below `max_roughness_m`. Curved tops (cans on
    their side, bottles) fail the first test; fitting the whole disc averages the sensor noise. The
    rim's lift is the larger of the steepest bending over the radius and the spread of the fitted
    surface around the rim from the rim's own plane (what the rim meets: a saddle, as on a bottle's
    shoulder, lifts it by more than either bending alone).
    """
    n = len(surface)
    if n == 0:
        return Seal(np.zeros(0, bool), np.zeros(0))
    axis, binormal, approach = rotations[:, :, 0], rotations[:, :, 1], rotations[:, :, 2]
    disc = _disc_pattern() * cup_radius_m
    samples = surface[:, None] + disc[None, :, :1] * axis[:, None] + disc[None, :, 1:] * binormal[:, None]
    measured = measured_at(points, intrinsics, samples) - surface[:, None]
    x = np.einsum("nsk,nk->ns", measured, axis)
    y = np.einsum("nsk,nk->ns", measured, binormal)
    h = -np.einsum("nsk,nk->ns", measured, approach)
    known = np.isfinite(h)
    x, y, h = (np.where(known, v, 0.0) for v in (x, y, h))
    design = np.stack([x * x, x * y, y * y, x, y, np.ones_like(x)], axis=-1) * known[..., None]
    normal_matrix = np.einsum("nsi,nsj->nij", design, design) + 1e-12 * np.eye(6)
    coefficients = np.linalg.solve(normal_matrix, np.einsum("nsi,ns->ni", design, h)[..., None])[..., 0]
    a, b, c, d, e = (coefficients[:, i] for i in range(5))
    residual = h - np.einsum("nsi,ni->ns", design, coefficients)
    count = known.sum(axis=1)
    roughness = np.sqrt((residual**2 * known).sum(axis=1) / np.maximum(count, 1))
    curvature = np.linalg.eigvalsh(np.stack([np.stack([a, b / 2], -1), np.stack([b / 2, c], -1)], -2))
    rim_gap = np.maximum(np.abs(curvature).max(axis=1) * cup_radius_m**2, _rim_spread(a, b, c, cup_radius_m))
    tilt = np.arctan(np.hypot(d, e))
    ok = (
        (count >= MIN_KNOWN_SHARE * disc.shape[0])
        & (rim_gap <= max_gap_m)
        & (tilt <= max_tilt_rad)
        & (roughness <= max_roughness_m)
    )
    return Seal(ok, rim_gap)
