"""Refinement with the depth image and the object's silhouette (section III-B): each face is moved to
the measured surface (the detector's z corrected), each candidate onto the real surface, and each
two-finger candidate gets the object's real width and a centre between its real contacts."""

from __future__ import annotations

import warnings
from dataclasses import replace

import numpy as np

from graspctl.core.camera import CameraIntrinsics
from graspctl.core.cuboid import Cuboid
from graspctl.pipeline.multimodal.faces import Face
from graspctl.pipeline.multimodal.feasibility import measured_at
from graspctl.pipeline.multimodal.visibility import ObjectView

FACE_BAND_M = 0.02  # measured points this close to a face's plane count as that face
MIN_FACE_POINTS = 10
WIDTH_STEP_M = 0.001
WIDTH_MARGIN_M = 0.015


def pixels_of(intrinsics: CameraIntrinsics, points: np.ndarray) -> np.ndarray:
    """Integer pixels (N, 2) as (column, row) of camera-frame points."""
    with np.errstate(invalid="ignore", divide="ignore"):
        projected = intrinsics.project(np.asarray(points, dtype=float).reshape(-1, 3))
    return np.nan_to_num(np.rint(projected), nan=-1, posinf=-1, neginf=-1).astype(int)


def corrected_face(face: Face, view: ObjectView) -> Face:
    """The face moved along its normal onto the measured surface: the densest offset of the visible
    points over the face (a 2 mm histogram), refined by their median near it. The densest, not the
    median of all: an oblique view also shows side faces, whose offsets spread over the band. The
    face's `depth` (the height of the faces perpendicular to it) changes by the same offset."""
    points = view.points[view.visible]
    points = points[np.isfinite(points).all(axis=1)]
    if len(points) < MIN_FACE_POINTS:
        return face
    relative = points - face.center
    (u1, u2), (d1, d2) = face.units, face.dims
    offsets = relative @ face.normal
    on_face = (
        (np.abs(relative @ u1) <= d1 / 2)
        & (np.abs(relative @ u2) <= d2 / 2)
        & (np.abs(offsets) < FACE_BAND_M)
    )
    if on_face.sum() < MIN_FACE_POINTS:
        return face
    counts, edges = np.histogram(offsets[on_face], bins=np.arange(-FACE_BAND_M, FACE_BAND_M + 1e-9, 0.002))
    mode = (edges[np.argmax(counts)] + edges[np.argmax(counts) + 1]) / 2
    near = on_face & (np.abs(offsets - mode) < 0.003)
    offset = float(np.median(offsets[near]))
    shift = offset * face.normal
    # the opposite face stays where it was: the perpendicular faces grow or shrink by the offset
    return replace(
        face, corners=face.corners + shift, center=face.center + shift, depth=max(face.depth + offset, 0.0)
    )


def surface_points(
    candidates_points: np.ndarray, normals: np.ndarray, view: ObjectView, pixels: np.ndarray
) -> np.ndarray:
    """Each candidate moved along its face normal onto the measured surface, where the measurement
    there is visible and on the face's plane (within FACE_BAND_M); only the height changes, so depth
    noise along an oblique camera ray does not slide the grasp sideways."""
    measured = np.full(candidates_points.shape, np.nan)
    r0, r1, c0, c1 = view.window
    cols, rows = pixels[:, 0], pixels[:, 1]
    inside = (rows >= r0) & (rows < r1) & (cols >= c0) & (cols < c1)
    measured[inside] = view.points[rows[inside] - r0, cols[inside] - c0]
    with np.errstate(invalid="ignore"):
        usable = (
            np.isfinite(measured).all(axis=1)
            & view.lookup(view.visible, pixels)
            & (np.abs(np.einsum("nk,nk->n", measured - candidates_points, normals)) < FACE_BAND_M)
        )
    along = np.einsum("nk,nk->n", np.where(usable[:, None], measured - candidates_points, 0.0), normals)
    return candidates_points + along[:, None] * normals


def refined_widths(
    surface: np.ndarray,
    rotations: np.ndarray,
    widths: np.ndarray,
    band_m: np.ndarray,
    view: ObjectView,
    intrinsics: CameraIntrinsics,
) -> tuple[np.ndarray, np.ndarray]:
    """The object's extent along each candidate's binormal and the offset of its middle.

    Points along the binormal line through the surface point are looked up in the silhouette; those
    whose measured depth lies more than `band_m` below the surface belong to lower parts (a bottle's
    shoulders under its neck) and do not count. The run of object pixels through the centre, joined
    with the cuboid's own extent, is what the open fingers must clear: depth only ever widens the
    cuboid (a short run is more often occlusion than a narrower object).
    """
    n = len(surface)
    if n == 0:
        return np.zeros(0), np.zeros(0)
    half = widths.max() / 2 + WIDTH_MARGIN_M
    steps = np.arange(-half, half + 1e-12, WIDTH_STEP_M)
    binormal, approach = rotations[:, :, 1], rotations[:, :, 2]
    samples = surface[:, None] + steps[None, :, None] * binormal[:, None]
    pixels = pixels_of(intrinsics, samples).reshape(n, len(steps), 2)
    on_object = view.lookup(view.silhouette, pixels)
    r0, r1, c0, c1 = view.window
    cols, rows = pixels[..., 0], pixels[..., 1]
    inside = (rows >= r0) & (rows < r1) & (cols >= c0) & (cols < c1)
    measured = np.full((*pixels.shape[:2], 3), np.nan)
    measured[inside] = view.points[rows[inside] - r0, cols[inside] - c0]
    below = np.einsum("nsk,nk->ns", measured - surface[:, None], approach)
    with np.errstate(invalid="ignore"):
        on_object &= ~(below > band_m[:, None])
    on_object &= np.abs(steps)[None, :] <= widths[:, None] / 2 + 2 * WIDTH_STEP_M
    centre = len(steps) // 2
    run = np.zeros_like(on_object)
    run[:, centre:] = np.cumprod(on_object[:, centre:], axis=1)
    run[:, centre::-1] |= np.cumprod(on_object[:, centre::-1], axis=1).astype(bool)
    # where the object's measured points lie across the binormal (an oblique view shows side faces
    # beyond the top's edge in the image, but not beyond it in space)
    lateral = np.einsum("nsk,nk->ns", measured - surface[:, None], binormal)
    lateral = np.where(run & np.isfinite(lateral), lateral, np.nan)
    with np.errstate(invalid="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN rows: no measured extent
        right = np.nan_to_num(np.nanmax(lateral, axis=1), nan=0.0)
        left = np.nan_to_num(-np.nanmin(lateral, axis=1), nan=0.0)
    # the fingers must clear both the cuboid and what the depth shows beyond it
    high = np.maximum(widths / 2, right)
    low = np.maximum(widths / 2, left)
    return high + low, (high - low) / 2


def hidden_side_widths(
    surface: np.ndarray,
    rotations: np.ndarray,
    widths: np.ndarray,
    depth_m: np.ndarray,
    points: np.ndarray,
    intrinsics: CameraIntrinsics,
    body: Cuboid,
    max_width_m: float,
    tolerance_m: float = 0.01,
) -> tuple[np.ndarray, np.ndarray]:
    """Openings widened where the object's far side is hidden from the camera, and the centre shifts.

    An oblique camera sees an object's front but not its back: a cuboid boxed from the visible points
    is too thin along the view, and the fingertip planned at its far face could land inside the real
    object. Where exactly one contact (`depth_m` below the surface along the approach, `widths / 2` out
    along -/+ binormal) is hidden behind the object itself (the measured point in front of it lies on
    `body`, nearer the centre than that contact by more than `tolerance_m`), the opening grows by up
    to the visible width (as far again behind as the camera sees in front), within `max_width_m`, on
    the hidden side only.

    surface : (n, 3) float, rotations : (n, 3, 3) float, widths, depth_m : (n,) float,
    points : (H, W, 3) float; returns widths (n,) and centre shifts along the binormal (n,).
    """
    binormal, approach = rotations[:, :, 1], rotations[:, :, 2]
    hidden = []
    for side in (-1.0, 1.0):
        contact = surface + side * (widths / 2)[:, None] * binormal + depth_m[:, None] * approach
        measured = measured_at(points, intrinsics, contact)
        with np.errstate(invalid="ignore"):
            behind = np.isfinite(measured[:, 2]) & (measured[:, 2] < contact[:, 2] - WIDTH_STEP_M * 3)
        on_body = np.zeros(len(contact), bool)
        if behind.any():
            on_body[behind] = body.contains(measured[behind], tol=tolerance_m)
        # the far face itself, seen edge-on past the top (a camera above the object), bounds the width;
        # a nearer part of the object in front of the contact (its front, seen from the side) does not
        lateral = np.einsum("nk,nk->n", measured - surface, binormal) * side
        with np.errstate(invalid="ignore"):
            unobserved = lateral < widths / 2 - tolerance_m
        hidden.append(behind & on_body & unobserved)
    one_side = hidden[0] ^ hidden[1]
    extra = np.where(one_side, np.clip(np.minimum(widths, max_width_m - widths), 0.0, None), 0.0)
    shift = np.where(hidden[1], 1.0, -1.0) * extra / 2
    return widths + extra, shift
