"""Ground truth for a capture: what evaluation scores planners and perception against."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from graspctl.core.cuboid import Cuboid


@dataclass
class PlanarPatch:
    """A flat region of an object's surface (suction ground truth), camera frame.

    `polygon` is the convex outline (k, 3) and `area` the true area, which is smaller when the region is
    not convex (a washer's face), so consumers can tell.
    """

    normal: np.ndarray
    polygon: np.ndarray
    area: float = 0.0

    def to_dict(self) -> dict:
        return {
            "normal": np.asarray(self.normal).tolist(),
            "polygon": np.asarray(self.polygon).tolist(),
            "area": self.area,
        }

    @classmethod
    def from_dict(cls, data: dict) -> PlanarPatch:
        return cls(
            np.asarray(data["normal"], dtype=float),
            np.asarray(data["polygon"], dtype=float),
            float(data.get("area", 0.0)),
        )


@dataclass
class ObjectLabel:
    """One labelled object; `pose` is 4x4 object-to-camera; `instance_id` is its instance-mask value.

    `points` (n, 3) are object-frame surface points, for datasets that publish points instead of a mesh
    (YCB-Video's `points.xyz`, 6-DoF GraspNet's object cloud, a foreground mask's pixels): ground truth
    of kind "points"; `points_partial` says they cover only the side the camera saw. `mesh` names a
    triangle mesh (kind "mesh") or, for display, the point file.
    """

    object_id: str
    class_name: str
    pose: np.ndarray
    metallic: bool = False
    mesh: str | None = None
    mass_kg: float | None = None
    cuboid: Cuboid | None = None
    instance_id: int | None = None
    visible_fraction: float | None = None
    patches: list[PlanarPatch] = field(default_factory=list)
    points: np.ndarray | None = None
    points_partial: bool = False

    def to_dict(self) -> dict:
        data = {
            "object_id": self.object_id,
            "class_name": self.class_name,
            "pose": np.asarray(self.pose).tolist(),
            "metallic": self.metallic,
            "mesh": self.mesh,
            "mass_kg": self.mass_kg,
            "cuboid": None if self.cuboid is None else self.cuboid.to_dict(),
            "instance_id": self.instance_id,
            "visible_fraction": self.visible_fraction,
            "patches": [p.to_dict() for p in self.patches],
        }
        if self.points is not None:
            data["points"] = np.asarray(self.points).tolist()
            data["points_partial"] = self.points_partial
        return data

    @classmethod
    def from_dict(cls, data: dict) -> ObjectLabel:
        cuboid = data.get("cuboid")
        points = data.get("points")
        return cls(
            object_id=str(data["object_id"]),
            class_name=str(data["class_name"]),
            pose=np.asarray(data["pose"], dtype=float).reshape(4, 4),
            metallic=bool(data.get("metallic", False)),
            mesh=data.get("mesh"),
            mass_kg=data.get("mass_kg"),
            cuboid=None if cuboid is None else Cuboid.from_dict(cuboid),
            instance_id=data.get("instance_id"),
            visible_fraction=data.get("visible_fraction"),
            patches=[PlanarPatch.from_dict(p) for p in data.get("patches", [])],
            points=None if points is None else np.asarray(points, dtype=float).reshape(-1, 3),
            points_partial=bool(data.get("points_partial", False)),
        )


@dataclass
class SceneLabels:
    """All labelled objects of a capture, plus scene structure when it is known.

    `table_plane` is (a, b, c, d) with a x + b y + c z + d = 0 in the camera frame, normal pointing up.
    """

    objects: list[ObjectLabel]
    table_plane: np.ndarray | None = None
    extras: dict = field(default_factory=dict)

    @property
    def ground_truth_kind(self) -> str:
        """ "points" when any object is known by points only; "pose" when every object is known by its
        pose alone (no mesh, cuboid or points: GraspNet-1Billion frames without their models); else
        "mesh" (a mesh, or a cuboid box)."""
        if any(o.points is not None for o in self.objects):
            return "points"
        if self.objects and all(o.mesh is None and o.cuboid is None for o in self.objects):
            return "pose"
        return "mesh"

    def by_id(self, object_id: str) -> ObjectLabel:
        for obj in self.objects:
            if obj.object_id == object_id:
                return obj
        raise KeyError(object_id)

    def to_dict(self) -> dict:
        return {
            "objects": [o.to_dict() for o in self.objects],
            "table_plane": None if self.table_plane is None else np.asarray(self.table_plane).tolist(),
            "extras": self.extras,
        }

    @classmethod
    def from_dict(cls, data: dict) -> SceneLabels:
        plane = data.get("table_plane")
        return cls(
            objects=[ObjectLabel.from_dict(o) for o in data.get("objects", [])],
            table_plane=None if plane is None else np.asarray(plane, dtype=float),
            extras=dict(data.get("extras", {})),
        )
