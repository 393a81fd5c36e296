"""Labelled datasets (as `graspctl synth` writes them): captures in any container plus labels and meshes.

The captures' own container carries labels inline (capture folders) or the dataset's `labels/` folder
holds them beside a bag, keyed by capture id; either way the captures come out with labels and masks.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Sized
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from graspctl.core.camera import CameraIntrinsics
from graspctl.core.capture import Capture
from graspctl.core.labels import SceneLabels
from graspctl.errors import CaptureFailure
from graspctl.io import image_codec
from graspctl.io.jsonfile import read_json_object
from graspctl.io.labels_json import read_labels
from graspctl.io.names import named_file
from graspctl.io.source_base import CaptureSource


@dataclass
class GroundTruth:
    capture_id: str
    labels: SceneLabels
    instance_mask: np.ndarray | None
    rest_points: np.ndarray | None = None  # (m, 3) measured points of no labelled object (points truth)
    intrinsics: CameraIntrinsics | None = None  # the capture's camera, where grasps are judged in its image
    workspace_mask: np.ndarray | None = None  # (h, w) bool: where the dataset says objects may be


DATASET_FILE = "dataset.json"
DATASET_SCHEMA = "graspctl.dataset/1"
_CONTAINERS = {"folder": "captures", "bag": "captures.bag", "rosbag2": "captures", "mcap": "captures.mcap"}


def container_name(fmt: str) -> str:
    return _CONTAINERS[fmt]


def is_dataset(path: Path) -> bool:
    return path.is_dir() and (path / DATASET_FILE).is_file()


class DatasetSource:
    """A labelled dataset; `open_inner` opens its captures' container (`sources.open_captures`)."""

    format = "dataset"

    def __init__(self, path: Path, open_inner: Callable[[Path], CaptureSource]) -> None:
        self.path = Path(path)
        self.description = read_json_object(self.path / DATASET_FILE, DATASET_SCHEMA)
        self.inner = open_inner(self.path / str(self.description["captures"]))
        self.format = f"dataset ({self.inner.format})"

    def __len__(self) -> int:
        if not isinstance(self.inner, Sized):  # a bag does not know how many pairs it holds
            raise TypeError(f"a {self.inner.format} source does not know its length")
        return len(self.inner)

    @property
    def scenario(self) -> str:
        return str(self.description.get("preset", "dataset"))

    def mesh_path(self, reference: str) -> Path:
        return self.path / reference

    def ground_truth(self) -> Iterator[GroundTruth]:
        """Labels and instance masks of every capture, read without decoding the images."""
        frames = self.path / self.description["captures"]
        folder = frames if frames.is_dir() and (frames / "camera.json").exists() else self.path / "labels"
        for labels_file in sorted(folder.glob("*.labels.json")):
            capture_id = labels_file.name[: -len(".labels.json")]
            yield GroundTruth(
                capture_id, read_labels(labels_file), _mask(folder / f"{capture_id}.instances.png", None)
            )

    def captures(self, skip_failures: bool = False) -> Iterator[Capture | CaptureFailure]:
        sidecar = self.path / "labels"
        for capture in self.inner.captures(skip_failures):
            if isinstance(capture, CaptureFailure):
                yield capture
                continue
            if capture.labels is None and sidecar.is_dir():
                labels_file = named_file(sidecar, capture.id, ".labels.json")
                if labels_file.exists():
                    capture.labels = read_labels(labels_file)
                instances = named_file(sidecar, capture.id, ".instances.png")
                capture.instance_mask = _mask(instances, capture.instance_mask)
                metallic = _mask(named_file(sidecar, capture.id, ".metallic.png"), None)
                capture.metallic_mask = capture.metallic_mask if metallic is None else metallic > 0
            yield capture

    def close(self) -> None:
        self.inner.close()

    def __enter__(self) -> DatasetSource:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _mask(path: Path, default: np.ndarray | None) -> np.ndarray | None:
    if not path.exists():
        return default
    return image_codec.load_image(path, cv2.IMREAD_UNCHANGED, "mask")
