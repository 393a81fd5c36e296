"""A gripper as the spheres planner sees it (paper 002, offline part), derived from its URDF: a point
cloud of its links at the pre-grasp configuration, special ellipsoids wrapping the palm and each finger,
support regions on the grasping side, and each finger's workspace filled with spheres."""

from __future__ import annotations

import hashlib
import itertools
from dataclasses import dataclass
from functools import cached_property, lru_cache
from pathlib import Path
from typing import Any

import numpy as np
from scipy.cluster.vq import kmeans2

from graspctl.grippers.drawing import collision_bodies
from graspctl.grippers.kinematics import GripperKinematics, finger_frames
from graspctl.grippers.registry import load_gripper
from graspctl.grippers.spec import GripperSpec
from graspctl.io.cache import cache_folder, read_entry, write_entry
from graspctl.pipeline.spheres.special_ellipsoid import SpecialEllipsoids, enclosing

CLOUD_POINTS = 500  # n_g
SPHERES_PER_FINGER = 10  # n_sp
PALM_PARTS = 3  # slabs of the palm along the approach, one special ellipsoid each
SUPPORT_THICKNESS_M = 0.006
WORKSPACE_SAMPLES = 1500
FIT_POINTS = 4000


@dataclass
class HandModel:
    """Everything in the gripper's base frame; fingers in the order of `fingertip_frames` (thumb first)."""

    name: str
    joint_names: list[str]
    q_open: np.ndarray
    cloud: np.ndarray
    ellipsoids: SpecialEllipsoids
    support: SpecialEllipsoids
    sphere_centres: np.ndarray  # (F, S, 3)
    sphere_radii: np.ndarray  # (F, S)
    finger_centroids: np.ndarray  # (F, 3)
    workspace_centroid: np.ndarray  # (3,)

    @cached_property
    def opposition_axes(self) -> np.ndarray:
        """3x3, columns x', y', z' among the base frame's signed axes: z' the one nearest the direction
        from the thumb's workspace centroid to the other fingers' (the Allegro's z, the Panda's -y), x'
        the one nearest the direction from the base's origin to the workspace centroid, away from the
        palm (the Allegro's x, the Panda's z). The encapsulation metric is written in these axes."""
        signed = np.vstack([np.eye(3), -np.eye(3)])
        opposition = self.finger_centroids[1:].mean(axis=0) - self.finger_centroids[0]
        z = signed[np.argmax(signed @ opposition)]
        across = signed[np.abs(signed @ z) < 0.5]
        x = across[np.argmax(across @ self.workspace_centroid)]
        return np.column_stack([x, np.cross(z, x), z])

    @cached_property
    def span_m(self) -> float:
        """The farthest apart a sphere of the thumb's workspace and one of another finger's lie: the
        widest object the hand can reach across between thumb and finger."""
        thumb, others = self.sphere_centres[0], self.sphere_centres[1:].reshape(-1, 3)
        return float(np.linalg.norm(thumb[:, None] - others[None], axis=2).max())


def _surface_samples(triangles: np.ndarray, count: int, rng: np.random.Generator) -> np.ndarray:
    """Points spread over triangles (T, 3, 3) by area."""
    areas = (
        np.linalg.norm(np.cross(triangles[:, 1] - triangles[:, 0], triangles[:, 2] - triangles[:, 0]), axis=1)
        / 2
    )
    chosen = rng.choice(len(triangles), count, p=areas / areas.sum())
    a, b = rng.random((2, count, 1))
    flip = (a + b) > 1
    a, b = np.where(flip, 1 - a, a), np.where(flip, 1 - b, b)
    picked = triangles[chosen]
    return picked[:, 0] + a * (picked[:, 1] - picked[:, 0]) + b * (picked[:, 2] - picked[:, 0])


def _slab(points: np.ndarray, towards: np.ndarray) -> SpecialEllipsoids:
    """A thin special ellipsoid just outside the ellipsoid wrapping `points`, on its side that looks most
    towards `towards` (where objects can touch without colliding)."""
    wrap = enclosing(points)
    centre, half = wrap.offsets[0].copy(), wrap.semi_axes[0].copy()
    direction = towards - centre
    axis = int(np.argmax(np.abs(direction)))
    centre[axis] += np.sign(direction[axis]) * (half[axis] + SUPPORT_THICKNESS_M / 2)
    half[axis] = SUPPORT_THICKNESS_M / 2
    return SpecialEllipsoids.axis_aligned(centre[None], half[None])


def build_hand_model(spec: GripperSpec, seed: int = 0) -> HandModel:
    kinematics = GripperKinematics(spec)
    rng = np.random.default_rng(seed)
    q_open = kinematics.open_configuration
    tips = spec.fingertip_frames
    chains = finger_frames(kinematics, tips)
    bodies = collision_bodies(spec, q_open)
    cloud = _surface_samples(np.concatenate([t for _, t in bodies]), CLOUD_POINTS, rng)
    # dense samples for fitting: the ellipsoids must hold every point of the surface, not only vertices
    finger_points = [
        _surface_samples(np.concatenate(parts), FIT_POINTS, rng)
        for parts in ([t for name, t in bodies if name in chain] for chain in chains)
        if parts
    ]
    palm_points = _surface_samples(
        np.concatenate([t for name, t in bodies if not any(name in chain for chain in chains)]),
        FIT_POINTS,
        rng,
    )
    workspaces = [
        _workspace(kinematics, spec, chain, q_open, points, rng)
        for chain, points in zip(chains, finger_points, strict=True)
    ]
    workspace_centroid = np.concatenate(workspaces).mean(axis=0)
    parts = []
    edges = np.linspace(palm_points[:, 2].min(), palm_points[:, 2].max(), PALM_PARTS + 1)
    for low, high in itertools.pairwise(edges):
        members = palm_points[(palm_points[:, 2] >= low - 1e-9) & (palm_points[:, 2] <= high + 1e-9)]
        if len(members) >= 4:
            parts.append(enclosing(members))
    parts += [enclosing(points) for points in finger_points if len(points) >= 4]
    ellipsoids = _stack(parts)
    if spec.kind == "parallel":  # the jaws' inner faces
        regions = [_slab(points, workspace_centroid) for points in finger_points if len(points)]
    else:  # a hand's palm (section III-C: "contact with ... the palm in case of robotic hand")
        regions = _quarters(_slab(palm_points, workspace_centroid))
    centres, radii = zip(*(_spheres(points, rng) for points in workspaces), strict=True)
    return HandModel(
        name=spec.name,
        joint_names=kinematics.joint_names,
        q_open=q_open,
        cloud=cloud,
        ellipsoids=ellipsoids,
        support=_stack(regions),
        sphere_centres=np.stack(centres),
        sphere_radii=np.stack(radii),
        finger_centroids=np.stack([w.mean(axis=0) for w in workspaces]),
        workspace_centroid=workspace_centroid,
    )


def _quarters(slab: SpecialEllipsoids) -> list[SpecialEllipsoids]:
    """The slab cut in two along each of its two long axes: four support regions, so that the
    multi-region reward (Algorithm 1) favours an object resting on the palm's whole face."""
    centre, half = slab.offsets[0], slab.semi_axes[0]
    long_axes = np.argsort(half)[1:]
    parts = []
    for signs in itertools.product((-1.0, 1.0), repeat=2):
        offset, semi = centre.copy(), half.copy()
        for axis, sign in zip(long_axes, signs, strict=True):
            semi[axis] = half[axis] / 2
            offset[axis] += sign * semi[axis]
        parts.append(SpecialEllipsoids.axis_aligned(offset[None], semi[None]))
    return parts


def _stack(parts: list[SpecialEllipsoids]) -> SpecialEllipsoids:
    return SpecialEllipsoids(
        np.concatenate([p.offsets for p in parts]),
        np.concatenate([p.semi_axes for p in parts]),
        np.concatenate([p.rotations for p in parts]),
    )


def _workspace(
    kinematics: GripperKinematics,
    spec: GripperSpec,
    chain: set[str],
    q_open: np.ndarray,
    finger_points: np.ndarray,
    rng: np.random.Generator,
) -> np.ndarray:
    """Where the finger's distal end can be, over its joint ranges with the other joints held open: the
    tip frame's origin for a hand's finger, the pad's face (the finger's side towards the other jaw)
    for a parallel jaw, carried by the tip frame's motion."""
    model = kinematics.model
    joints = [j for j in range(1, model.njoints) if model.names[j] in chain]
    samples = np.repeat(q_open[None], WORKSPACE_SAMPLES, axis=0)
    for joint in joints:
        index = model.joints[joint].idx_q
        samples[:, index] = rng.uniform(kinematics.lower[index], kinematics.upper[index], WORKSPACE_SAMPLES)
    tip = next(name for name in spec.fingertip_frames if name in chain)
    start = kinematics.forward(q_open, [tip])[tip]
    if spec.kind == "parallel":
        inner = np.argmin(np.abs(finger_points[:, 1]))  # the jaw's face nearest the closing axis
        face = finger_points[np.abs(finger_points[:, 1] - finger_points[inner, 1]) < 0.002]
        distal = face[rng.choice(len(face), min(len(face), 12), replace=False)]
    else:
        distal = start[:3, 3][None]
    local = (distal - start[:3, 3]) @ start[:3, :3]
    moved = []
    for q in samples:
        pose = kinematics.forward(q, [tip])[tip]
        moved.append(local @ pose[:3, :3].T + pose[:3, 3])
    return np.concatenate(moved)


def _spheres(points: np.ndarray, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """n_sp spheres whose union covers the workspace samples (k-means centres, farthest member radius)."""
    centres, labels = kmeans2(points, SPHERES_PER_FINGER, seed=rng, minit="++")
    radii = np.array(
        [
            np.linalg.norm(points[labels == k] - centres[k], axis=1).max() if np.any(labels == k) else 1e-3
            for k in range(SPHERES_PER_FINGER)
        ]
    )
    return centres, np.maximum(radii, 0.005)


@lru_cache(maxsize=4)
def hand_model(name: str) -> HandModel:
    """The built-in gripper's model (see `hand_model_for`)."""
    return hand_model_for(load_gripper(name))


_BUILT: dict[str, HandModel] = {}
CACHE_VERSION = 2  # raise when the model's construction changes


def hand_model_for(spec: GripperSpec) -> HandModel:
    """The model of any gripper description: computed once, then kept in memory and in the cache
    folder (`$GRASPCTL_CACHE`, else ~/.cache/graspctl), keyed by the description and its URDF's bytes."""
    key = _model_key(spec)
    if key in _BUILT:
        return _BUILT[key]
    path = cache_folder() / "hand_models" / f"{spec.name}-{key}.npz"
    model = _read_model(path)
    if model is None:
        model = build_hand_model(spec)
        _write_model(path, model)
    _BUILT[key] = model
    return model


def _model_key(spec: GripperSpec) -> str:
    digest = hashlib.sha256(f"{CACHE_VERSION}|{spec}|{CLOUD_POINTS}|{SPHERES_PER_FINGER}".encode())
    if spec.urdf and Path(spec.urdf).is_file():
        digest.update(Path(spec.urdf).read_bytes())
    return digest.hexdigest()[:16]


_SHAPES = ("ellipsoids", "support")
_ARRAYS = ("q_open", "cloud", "sphere_centres", "sphere_radii", "finger_centroids", "workspace_centroid")
_ENTRY = (
    "name",
    "joint_names",
    *_ARRAYS,
    *(f"{prefix}_{part}" for prefix in _SHAPES for part in ("offsets", "semi_axes", "rotations")),
)


def _write_model(path: Path, model: HandModel) -> None:
    arrays: dict[str, Any] = {name: getattr(model, name) for name in _ARRAYS}
    for prefix in _SHAPES:
        shapes = getattr(model, prefix)
        arrays |= {f"{prefix}_offsets": shapes.offsets, f"{prefix}_semi_axes": shapes.semi_axes}
        arrays[f"{prefix}_rotations"] = shapes.rotations
    arrays |= {"name": np.array(model.name), "joint_names": np.array(model.joint_names)}
    write_entry(path, arrays)


def _read_model(path: Path) -> HandModel | None:
    """The cached model, or None when there is none or the entry is damaged (then rebuilt)."""
    data = read_entry(path, _ENTRY)
    if data is None:
        return None
    shapes = {
        prefix: SpecialEllipsoids(
            data[f"{prefix}_offsets"], data[f"{prefix}_semi_axes"], data[f"{prefix}_rotations"]
        )
        for prefix in _SHAPES
    }
    return HandModel(
        name=str(data["name"]),
        joint_names=[str(n) for n in data["joint_names"]],
        ellipsoids=shapes["ellipsoids"],
        support=shapes["support"],
        **{name: data[name] for name in _ARRAYS},
    )
