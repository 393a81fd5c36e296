"""ACRONYM grasp files (HDF5): gripper poses on one mesh with the success labels of a physics simulator
(NVIDIA FleX: the fingers close, then the gripper shakes).

- `grasps/transforms` (n, 4, 4): the gripper's poses in the scaled mesh frame (ACRONYM's gripper frame:
  origin at the hand's base, z the approach, the fingers closing along x);
- `grasps/qualities/flex/object_in_gripper` (n,): 1 where the object stayed in the gripper;
- `gripper/type`, `gripper/configuration` (opening per finger); `object/file` (the mesh, relative to
  the folder above `grasps/`), `object/scale`, `object/mass`, `object/friction`.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from graspctl.core.transforms import is_rigid
from graspctl.errors import InputError

MAX_GRASPS = 100_000  # the most grasps a file may hold (ACRONYM's have 2000 each)


@dataclass
class AcronymGrasps:
    """One ACRONYM file: poses (n, 4, 4) in the scaled mesh frame, labels (n,) bool, and the object."""

    path: Path
    transforms: np.ndarray
    success: np.ndarray
    gripper: str
    opening_per_finger_m: float
    mesh: Path
    scale: float
    mass_kg: float
    friction: float


def read_acronym(path: str | Path) -> AcronymGrasps:
    """Read and check an ACRONYM grasp file; an InputError naming the file and field when it is not one."""
    import h5py

    path = Path(path)
    try:
        handle = h5py.File(path, "r")
    except OSError as err:
        raise InputError(path, f"not a readable HDF5 file ({err})") from None
    with handle:
        try:
            transforms = _array(handle, "grasps/transforms", path)
            labels = _array(handle, "grasps/qualities/flex/object_in_gripper", path)
            gripper = _text(handle["gripper/type"][()])
            configuration = _array(handle, "gripper/configuration", path)
            mesh = _text(handle["object/file"][()])
            scale = float(handle["object/scale"][()])
            mass = float(handle["object/mass"][()])
            friction = float(handle["object/friction"][()])
        except (KeyError, TypeError, ValueError) as err:
            raise InputError(path, f"not an ACRONYM grasp file ({err})") from None
    n = len(transforms)
    if transforms.shape != (n, 4, 4) or not 0 < n <= MAX_GRASPS:
        raise InputError(path, f"grasps/transforms has shape {transforms.shape}, not (n, 4, 4)")
    if labels.shape != (n,) or not np.isin(labels, (0, 1)).all():
        raise InputError(path, "grasps/qualities/flex/object_in_gripper must hold one 0 or 1 per grasp")
    if not all(is_rigid(t) for t in transforms):
        raise InputError(path, "grasps/transforms holds a matrix that is not a rigid transform")
    for name, value in (("object/scale", scale), ("object/mass", mass), ("object/friction", friction)):
        if not np.isfinite(value) or value <= 0:
            raise InputError(path, f"{name} must be a positive number, not {value}")
    if configuration.size != 1 or not 0 < float(configuration[0]) < 1:
        raise InputError(path, "gripper/configuration must hold one opening per finger (m)")
    mesh_path = (path.parent.parent / mesh).resolve()
    if path.parent.parent.resolve() not in mesh_path.parents:
        raise InputError(path, f"object/file {mesh!r} points outside the dataset's folder")
    return AcronymGrasps(
        path,
        transforms,
        labels.astype(bool),
        gripper,
        float(configuration[0]),
        mesh_path,
        scale,
        mass,
        friction,
    )


def _array(handle: object, name: str, path: Path) -> np.ndarray:
    dataset = handle[name]  # type: ignore[index]
    if dataset.size > MAX_GRASPS * 16:  # read only after its size is known
        raise InputError(path, f"{name} is too large ({dataset.size} values)")
    return np.asarray(dataset[()], dtype=float)


def _text(value: object) -> str:
    return value.decode() if isinstance(value, bytes) else str(value)
