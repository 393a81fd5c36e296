"""The multi-cup hand on a surface: where its cups land for a pose (u, v, theta) and which of them to
activate (section IV-E of the multi-cup paper): each cup disk, drawn in surface image coordinates, is
mapped into the capture's image through the inverse of G (eq. 3) and is activated when more than `th`
of its area lies on the surface mask."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from graspctl.core.grasp import Grasp
from graspctl.grippers.spec import GripperSpec
from graspctl.pipeline.msc.homography import SurfaceView, apply_homography

ACTIVATION_THRESHOLD = 0.9  # the paper's th


@dataclass(frozen=True)
class CupLayout:
    """Cup centres (C, 2) in the hand plane (metres, along the hand's axis and binormal), one radius."""

    centres: np.ndarray
    radius: float
    force_n: float
    outline: tuple[float, float]

    @classmethod
    def of(cls, gripper: GripperSpec) -> CupLayout:
        if gripper.kind != "multi_cup" or gripper.cup_layout is None or not gripper.cup_diameters_m:
            raise ValueError(
                f"gripper {gripper.name} is not a multi-cup hand (kind multi_cup with a cup layout)"
            )
        centres = np.asarray(gripper.cup_layout, dtype=float)
        span = np.ptp(centres, axis=0) + max(gripper.cup_diameters_m)
        outline = gripper.hand_outline_m or (float(span[0]), float(span[1]))
        return cls(centres, max(gripper.cup_diameters_m) / 2, gripper.cup_force_n or 5.0, outline)

    @property
    def count(self) -> int:
        return len(self.centres)

    def symmetry_period(self) -> float:
        """The smallest rotation (pi/2, pi or 2 pi) that maps the layout and outline onto themselves, so
        that sampling theta beyond it repeats poses."""
        square = abs(self.outline[0] - self.outline[1]) < 1e-9
        for period in ((np.pi / 2,) if square else ()) + (np.pi,):
            c, s = np.cos(period), np.sin(period)
            turned = self.centres @ np.array([[c, s], [-s, c]])
            gaps = np.linalg.norm(turned[:, None] - self.centres[None], axis=2).min(axis=1)
            if gaps.max() < 1e-6:
                return period
        return 2 * np.pi

    def cup_offsets(self, centres: np.ndarray, thetas: np.ndarray) -> np.ndarray:
        """Cup centres (N, C, 2) in surface coordinates for hand centres (N, 2) turned by thetas (N,)
        about the approach."""
        c, s = np.cos(thetas)[:, None], np.sin(thetas)[:, None]
        x, y = self.centres[:, 0][None], self.centres[:, 1][None]
        return np.stack([c * x - s * y, s * x + c * y], axis=-1) + np.asarray(centres)[:, None, :]

    def hand_rotation(self, view: SurfaceView, theta: float) -> np.ndarray:
        """Grasp rotation [axis, binormal, approach] of the hand turned by theta on the surface."""
        axis = np.cos(theta) * view.rotation[:, 0] + np.sin(theta) * view.rotation[:, 1]
        approach = view.approach
        return np.column_stack([axis, np.cross(approach, axis), approach])


def disk_samples(count: int = 32) -> np.ndarray:
    """Evenly spread points (count, 2) filling the unit disk (a sunflower pattern), for area ratios."""
    index = np.arange(count) + 0.5
    radius = np.sqrt(index / count)
    angle = index * np.pi * (3 - np.sqrt(5))
    return np.column_stack([radius * np.cos(angle), radius * np.sin(angle)])


def on_mask_ratios(
    mask: np.ndarray, view: SurfaceView, cup_offsets: np.ndarray, radius: float, samples: np.ndarray
) -> np.ndarray:
    """The share of each cup disk (N, C) that lies on `mask` (H, W bool, the capture's image): disk
    points in surface image coordinates, mapped to the image by G^-1."""
    disks = cup_offsets[..., None, :] + radius * samples  # (N, C, S, 2)
    in_surface_image = view.surface_pixels(disks.reshape(-1, 2))
    in_image = apply_homography(np.linalg.inv(view.pixel_homography()), in_surface_image)
    cols = np.round(in_image[:, 0]).astype(np.int64)
    rows = np.round(in_image[:, 1]).astype(np.int64)
    inside = (cols >= 0) & (cols < mask.shape[1]) & (rows >= 0) & (rows < mask.shape[0])
    hit = np.zeros(len(cols), dtype=bool)
    hit[inside] = mask[rows[inside], cols[inside]]
    return hit.reshape(disks.shape[:-1]).mean(axis=-1)


def activation(ratios: np.ndarray, threshold: float = ACTIVATION_THRESHOLD) -> np.ndarray:
    """a_i = 1 where the cup's area on the surface exceeds `threshold` of the cup (N, C int)."""
    return (ratios > threshold).astype(np.int64)


def multi_cup_grasp(
    view: SurfaceView,
    layout: CupLayout,
    centre: np.ndarray,
    theta: float,
    active: np.ndarray,
    object_id: str,
    score: float,
    scores: dict[str, float],
    object_class: str = "",
) -> Grasp:
    """The grasp JSON form of a hand pose on a surface: position = the hand centre on the surface,
    contacts = the active cups' centres, cup_pattern = a."""
    offsets = layout.cup_offsets(np.asarray(centre, dtype=float)[None], np.array([theta]))[0]
    cups = view.point(offsets)
    return Grasp(
        object_id=object_id,
        object_class=object_class,
        modality="multi_cup",
        position=view.point(np.asarray(centre, dtype=float)[None])[0],
        rotation=layout.hand_rotation(view, theta),
        score=float(score),
        contacts=cups[np.asarray(active, dtype=bool)],
        cup_pattern=[int(a) for a in active],
        scores={k: float(v) for k, v in scores.items()},
    )
