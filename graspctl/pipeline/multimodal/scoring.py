"""Object and grasp scores (section III-C, eqs. 1-6), each in [0, 1].

Eqs. (1) and (3) are written so that they never divide by zero: when every object has the same
height (or the same number of collisions), every object scores 1 on that term.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from graspctl.core.option_checks import all_non_negative


@dataclass(frozen=True)
class ObjectWeights:
    depth: float = 2.0  # w1: the top object matters most, as in the paper's experiments
    visibility: float = 1.0  # w2
    collisions: float = 1.0  # w3

    def __post_init__(self) -> None:
        all_non_negative(self, ("depth", "visibility", "collisions"))


@dataclass(frozen=True)
class GraspWeights:
    barycenter: float = 1.0  # w4 (two-finger) and w6 (suction)
    numerosity: float = 1.0  # w5 and w7
    smaller_side: float = 0.25  # the paper's optional preference for closing across the shorter side, as a
    # share of the face's half diagonal a grasp across it may lie farther from the centre and still win

    def __post_init__(self) -> None:
        all_non_negative(self, ("barycenter", "numerosity", "smaller_side"))


def depth_scores(heights: np.ndarray) -> np.ndarray:
    """Eq. (1): 1 for the highest object, 0 for the deepest, linear in between."""
    heights = np.asarray(heights, dtype=float)
    span = heights.max() - heights.min() if heights.size else 0.0
    if span <= 1e-12:
        return np.ones_like(heights)
    return 1.0 - (heights.max() - heights) / span


def collision_scores(counts: np.ndarray) -> np.ndarray:
    """Eq. (3): 1 for the object with the fewest collisions, 0 for the most."""
    counts = np.asarray(counts, dtype=float)
    span = counts.max() - counts.min() if counts.size else 0.0
    if span <= 0:
        return np.ones_like(counts)
    return 1.0 - (counts - counts.min()) / span


def object_totals(
    depth: np.ndarray, visibility: np.ndarray, collisions: np.ndarray, weights: ObjectWeights
) -> np.ndarray:
    """Eq. (4): the weighted mean of the three object scores."""
    w = weights
    total = w.depth * depth + w.visibility * visibility + w.collisions * collisions
    return total / (w.depth + w.visibility + w.collisions)


def barycenter_scores(offsets: np.ndarray, face_radius: np.ndarray) -> np.ndarray:
    """1 at the face centre, falling linearly to 0 at the face's corners.

    The paper's 1 - |c - t| in metres barely varies over a face; dividing by the half diagonal keeps
    the same order and uses the whole [0, 1] range.
    """
    return np.clip(1.0 - offsets / np.maximum(face_radius, 1e-9), 0.0, 1.0)


def flatness_scores(rim_lift_m: np.ndarray, limit_m: float) -> np.ndarray:
    """Sideways suction's seal score (n,): 1 where the rim meets the surface all round, falling
    linearly to 0 at the seal's lift limit `limit_m`; 0 where the lift was not measured (NaN).
    Sideways the seal carries the object's weight in shear, so the flatter surface is the better one.

    rim_lift_m : (n,) float."""
    lift = np.nan_to_num(np.asarray(rim_lift_m, dtype=float), nan=np.inf)
    return np.clip(1.0 - lift / max(limit_m, 1e-9), 0.0, 1.0)


def grasp_totals(
    barycenter: np.ndarray, numerosity: float, smaller_side: np.ndarray | None, weights: GraspWeights
) -> np.ndarray:
    """Eqs. (5) and (6): weighted mean of barycenter, numerosity and (two-finger) smaller-side scores."""
    w = weights
    total = w.barycenter * barycenter + w.numerosity * numerosity
    norm = w.barycenter + w.numerosity
    if smaller_side is not None and w.smaller_side > 0:
        total = total + w.smaller_side * smaller_side.astype(float)
        norm += w.smaller_side
    return total / norm
