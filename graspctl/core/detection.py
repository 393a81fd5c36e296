"""Per-object perception output that the planners consume."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from graspctl.core.cuboid import Cuboid


@dataclass
class Detection:
    """One object in a capture, in the camera frame.

    `pose` (4x4 object-to-camera) and `mesh` are present when a pose estimator or the labels provide them;
    `mask` is the object's 2-D silhouette (HxW bool) when segmentation produced one; `top_flat` tells
    planners whether suction on the top surface can seal (None when unknown); `truncated` says the
    image border cuts the object, so its cuboid holds only the part the camera saw.
    """

    object_id: str
    class_name: str
    cuboid: Cuboid
    metallic: bool = False
    pose: np.ndarray | None = None
    mesh: str | None = None
    mask: np.ndarray | None = None
    score: float = 1.0
    top_flat: bool | None = None
    truncated: bool = False
    pose_score: float | None = None  # a pose estimator's verification score in [0, 1]

    def to_dict(self) -> dict:
        """JSON form; the mask is stored beside the JSON by the writer, not inline."""
        return {
            "object_id": self.object_id,
            "class_name": self.class_name,
            "cuboid": self.cuboid.to_dict(),
            "metallic": self.metallic,
            "pose": None if self.pose is None else np.asarray(self.pose).tolist(),
            "mesh": self.mesh,
            "score": self.score,
            "top_flat": self.top_flat,
            "truncated": self.truncated,
            "pose_score": self.pose_score,
        }

    @classmethod
    def from_dict(cls, data: dict, mask: np.ndarray | None = None) -> Detection:
        pose = data.get("pose")
        if pose is not None:
            pose = np.asarray(pose, dtype=float)
            if pose.shape != (4, 4) or not np.isfinite(pose).all():
                raise ValueError("pose must be a finite 4x4 matrix")
        pose_score = data.get("pose_score")
        return cls(
            object_id=str(data["object_id"]),
            class_name=str(data["class_name"]),
            cuboid=Cuboid.from_dict(data["cuboid"]),
            metallic=bool(data.get("metallic", False)),
            pose=pose,
            mesh=data.get("mesh"),
            mask=mask,
            score=float(data.get("score", 1.0)),
            top_flat=data.get("top_flat"),
            truncated=bool(data.get("truncated", False)),
            pose_score=None if pose_score is None else float(pose_score),
        )
