"""YCB-Video frames: `NNNNNN-color.png`, `-depth.png`, `-label.png`, `-meta.mat`, with `classes.txt` and
`models/<class>/points.xyz` beside them.
Labels carry each object's pose and a cuboid from its model points."""

from __future__ import annotations

from collections.abc import Callable
from functools import partial
from pathlib import Path

import cv2
import numpy as np

from graspctl.core.camera import CameraIntrinsics
from graspctl.core.capture import Capture
from graspctl.core.cuboid import Cuboid
from graspctl.core.labels import ObjectLabel, SceneLabels
from graspctl.core.transforms import make_transform
from graspctl.errors import InputError
from graspctl.io import image_codec
from graspctl.io.source_base import FileFrameSource

_META = "-meta.mat"


def is_ycb_video(path: Path) -> bool:
    return path.is_dir() and any(path.glob(f"*{_META}"))


class YcbVideoSource(FileFrameSource):
    format = "ycb-video"

    def __init__(self, path: Path) -> None:
        self.path = Path(path)
        classes_path = self.path / "classes.txt"
        if not classes_path.exists():
            raise InputError(classes_path, "YCB-Video folder without classes.txt")
        self.classes = [c.strip() for c in classes_path.read_text().splitlines() if c.strip()]
        self.frame_ids = sorted(p.name[: -len(_META)] for p in self.path.glob(f"*{_META}"))
        self._models: dict[str, np.ndarray] = {}

    def frames(self) -> list[tuple[str, Callable[[], Capture]]]:
        return [(frame, partial(self.read, index, frame)) for index, frame in enumerate(self.frame_ids)]

    def model_points(self, class_name: str) -> np.ndarray:
        if class_name not in self._models:
            path = self.path / "models" / class_name / "points.xyz"
            try:
                self._models[class_name] = np.loadtxt(path, dtype=np.float64)
            except OSError:
                raise InputError(path, f"model points of {class_name} are missing") from None
        return self._models[class_name]

    def read(self, index: int, frame: str) -> Capture:
        from scipy.io import loadmat

        meta_path = self.path / f"{frame}{_META}"
        try:
            meta = loadmat(str(meta_path))
            factor = float(np.asarray(meta["factor_depth"]).ravel()[0])
            K = np.asarray(meta["intrinsic_matrix"], dtype=float)
            class_ids = np.asarray(meta["cls_indexes"]).ravel().astype(int)
            poses = np.asarray(meta["poses"], dtype=float).reshape(3, 4, -1)
        except (OSError, KeyError, ValueError, IndexError, TypeError) as err:
            raise InputError(meta_path, f"not a YCB-Video meta file ({err})") from None
        if not (np.isfinite(factor) and factor > 0):
            raise InputError(meta_path, f"factor_depth must be a positive number, not {factor}")
        unknown = [int(c) for c in class_ids if not 1 <= c <= len(self.classes)]
        if unknown:
            raise InputError(
                meta_path, f"class id {unknown[0]} is not in classes.txt (1-{len(self.classes)})"
            )
        if poses.shape[2] != len(class_ids):
            raise InputError(meta_path, f"{len(class_ids)} class ids but {poses.shape[2]} poses")
        color = image_codec.load_image(self.path / f"{frame}-color.png", cv2.IMREAD_COLOR)
        depth_raw = image_codec.load_image(self.path / f"{frame}-depth.png", cv2.IMREAD_UNCHANGED)
        label = image_codec.load_image(self.path / f"{frame}-label.png", cv2.IMREAD_UNCHANGED)
        height, width = depth_raw.shape
        objects = []
        for i, class_id in enumerate(class_ids):
            name = self.classes[class_id - 1]
            pose = make_transform(poses[:, :3, i], poses[:, 3, i])
            objects.append(
                ObjectLabel(
                    object_id=f"{i}:{name}",
                    class_name=name,
                    pose=pose,
                    cuboid=Cuboid.from_model_points(pose, self.model_points(name)),
                    instance_id=int(class_id),
                    mesh=str(self.path / "models" / name / "points.xyz"),
                    points=self.model_points(name),
                )
            )
        return Capture(
            id=frame,
            stamp_ns=index,
            color=np.ascontiguousarray(color[:, :, ::-1]),
            depth=image_codec.to_depth_metres(depth_raw, 1.0 / factor),
            intrinsics=CameraIntrinsics(width, height, K),
            instance_mask=label,
            labels=SceneLabels(objects, extras={"factor_depth": factor}),
            source_path=str(self.path),
            source_index=index,
        )
