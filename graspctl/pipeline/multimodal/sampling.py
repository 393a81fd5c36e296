"""Grasp synthesis on upward faces (section III-A): two-finger samples along each graspable side and
suction samples in rings around the face centre, as parallel arrays so later stages filter in bulk."""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np

from graspctl.pipeline.multimodal.faces import Face


@dataclass
class Candidates:
    """N grasp candidates of one modality on one object.

    `points` lie on the cuboid face; `rotations` have columns [axis, binormal, approach];
    `widths` is the cuboid's extent along the binormal (the two-finger opening before refinement, 0 for
    suction); `offsets` the distance from the face centre and `face_radius` the face's half diagonal
    (together the barycenter score); `smaller_side` marks two-finger samples closing across the
    face's shorter side.
    """

    modality: str
    face: np.ndarray
    points: np.ndarray
    rotations: np.ndarray
    widths: np.ndarray
    offsets: np.ndarray
    face_radius: np.ndarray
    smaller_side: np.ndarray
    face_depth: np.ndarray

    def __len__(self) -> int:
        return len(self.points)

    def subset(self, keep: np.ndarray) -> Candidates:
        values = {f.name: getattr(self, f.name) for f in fields(self)}
        return Candidates(**{k: v if k == "modality" else v[keep] for k, v in values.items()})

    @classmethod
    def concatenate(cls, modality: str, parts: list[Candidates]) -> Candidates:
        if not parts:
            return cls.empty(modality)
        names = [f.name for f in fields(cls) if f.name != "modality"]
        return cls(modality, **{n: np.concatenate([getattr(p, n) for p in parts]) for n in names})

    @classmethod
    def empty(cls, modality: str) -> Candidates:
        return cls(
            modality,
            np.zeros(0, int),
            np.zeros((0, 3)),
            np.zeros((0, 3, 3)),
            np.zeros(0),
            np.zeros(0),
            np.zeros(0),
            np.zeros(0, bool),
            np.zeros(0),
        )


def grasp_frame(axis: np.ndarray, approach: np.ndarray) -> np.ndarray:
    """Rotation [axis, binormal, approach] with binormal = approach x axis (right-handed; the paper's
    axis x approach would give det = -1)."""
    return np.column_stack([axis, np.cross(approach, axis), approach])


def two_finger_candidates(
    face: Face, clearance_m: float, stride_m: float, fingertip_length_m: float
) -> Candidates:
    """Both sides of the face: the fingers close across a side narrower than the clearance, and the
    grasp slides along the other side in steps of `stride_m` (g = 0, 1, -1, 2, -2, ...), keeping the
    fingertip on the face."""
    approach = -face.normal
    dims, units = face.dims, face.units
    parts = []
    for side in (0, 1):
        axis, length, width = units[side], dims[side], dims[1 - side]
        if width >= clearance_m:
            continue
        reach = max(0.0, length / 2 - fingertip_length_m / 2)
        steps = int(np.floor(reach / stride_m + 1e-9))
        g = np.array([0] + [s * k for k in range(1, steps + 1) for s in (1, -1)], dtype=float)
        d = g * stride_m
        n = len(d)
        parts.append(
            Candidates(
                "two_finger",
                np.full(n, face.index),
                face.center + d[:, None] * axis,
                np.repeat(grasp_frame(axis, approach)[None], n, axis=0),
                np.full(n, width),
                np.abs(d),
                np.full(n, np.hypot(*dims) / 2),
                np.full(n, width <= length),
                np.full(n, face.depth),
            )
        )
    return Candidates.concatenate("two_finger", parts)


MAX_SUCTION_CANDIDATES = 100_000  # per face; a 0.36 m face at the smallest ring step (1 mm) stays below


def suction_candidates(face: Face, ring_step_m: float) -> Candidates:
    """Rings r = m * delta up to half the shorter side; ring m holds 6 m samples (angular step
    rho = 60 degrees / m), so neighbouring samples are about delta apart everywhere."""
    u1, u2 = face.units
    rings = int(np.floor(min(face.dims) / 2 / ring_step_m + 1e-9))
    count = 1 + 3 * rings * (rings + 1)  # 1 + sum of 6 m over m = 1..rings
    if count > MAX_SUCTION_CANDIDATES:
        raise ValueError(
            f"a {min(face.dims):.2f} m face at ring_step_m={ring_step_m} gives {count} suction candidates, "
            f"more than the {MAX_SUCTION_CANDIDATES} that fit in bounded memory: raise ring_step_m"
        )
    radii, angles = [0.0], [0.0]
    for m in range(1, rings + 1):
        gamma = np.arange(6 * m) * (2 * np.pi / (6 * m))
        radii += [m * ring_step_m] * len(gamma)
        angles += list(gamma)
    r, gamma = np.array(radii), np.array(angles)
    points = face.center + (r * np.cos(gamma))[:, None] * u1 + (r * np.sin(gamma))[:, None] * u2
    n = len(points)
    return Candidates(
        "suction",
        np.full(n, face.index),
        points,
        np.repeat(grasp_frame(u1, -face.normal)[None], n, axis=0),
        np.zeros(n),
        r,
        np.full(n, np.hypot(*face.dims) / 2),
        np.zeros(n, bool),
        np.full(n, face.depth),
    )
