"""Folder captures: the plain on-disk layout any recording can be exported to.

    <folder>/
      camera.json            {"width", "height", "K" (3x3), "distortion" (optional),
                              "depth_scale": metres per unit of 16-bit depth PNGs (default 0.001)}
      frames.json            optional: {"frames": [{"id", "stamp_ns", "T_world_camera": 4x4 | null}]}
      <id>.color.png|.jpg    RGB colour
      <id>.depth.png         16-bit depth, metres = value * depth_scale, 0 = no reading
        or <id>.depth.npy    float32 metres, NaN = no reading
      <id>.metallic.png      optional 8-bit mask (non-zero = metallic)
      <id>.instances.png     optional 8- or 16-bit instance ids (0 = background)
      <id>.labels.json       optional SceneLabels (`graspctl.labels/1`)

Without frames.json the frames are the `*.color.*` files in name order, stamped 0, 1, 2... ns.
"""

from __future__ import annotations

import json
import os
from collections import deque
from collections.abc import Iterable, Iterator
from concurrent.futures import Future, ThreadPoolExecutor
from pathlib import Path

import cv2
import numpy as np

from graspctl.core.camera import CameraIntrinsics
from graspctl.core.capture import Capture
from graspctl.errors import CaptureFailure, InputError
from graspctl.io import image_codec
from graspctl.io.atomic import atomic_path
from graspctl.io.jsonfile import read_json_object
from graspctl.io.labels_json import read_labels, write_labels
from graspctl.io.limits import over_limit
from graspctl.io.names import check_name, named_file

CAMERA_FILE = "camera.json"
FRAMES_FILE = "frames.json"
COLOR_SUFFIXES = (".png", ".jpg", ".jpeg")
DECODE_THREADS = min(4, os.cpu_count() or 1)
READ_AHEAD = 2 * DECODE_THREADS


def is_capture_folder(path: Path) -> bool:
    return path.is_dir() and (path / CAMERA_FILE).is_file()


class FolderSource:
    format = "folder"

    def __init__(self, path: Path) -> None:
        self.path = Path(path)
        camera_path = self.path / CAMERA_FILE
        camera = read_json_object(camera_path)
        try:
            self.intrinsics = CameraIntrinsics.from_dict(camera)
            self.depth_scale = float(camera.get("depth_scale", 0.001))
        except (KeyError, TypeError, ValueError) as err:
            raise InputError(camera_path, f"bad camera description ({err})") from None
        if (reason := over_limit(self.intrinsics.width, self.intrinsics.height)) is not None:
            raise InputError(camera_path, f"the camera {reason}")
        if not (np.isfinite(self.depth_scale) and self.depth_scale > 0):
            raise InputError(camera_path, f"depth_scale must be a positive number, not {self.depth_scale}")
        self.frames = self._frames()

    def _frames(self) -> list[dict]:
        frames_path = self.path / FRAMES_FILE
        if frames_path.exists():
            frames = read_json_object(frames_path).get("frames")
            if not isinstance(frames, list):
                raise InputError(frames_path, "expected {'frames': [...]}")
            seen: set[str] = set()
            for index, frame in enumerate(frames):
                if not isinstance(frame, dict) or "id" not in frame:
                    raise InputError(frames_path, f"frame {index} has no id")
                frame_id = check_name(str(frame["id"]), frames_path, f"frame {index}'s id")
                if frame_id in seen:
                    raise InputError(frames_path, f"frame id {frame_id!r} is listed twice")
                seen.add(frame_id)
            return frames
        names = sorted(p.name.split(".color.")[0] for p in self.path.glob("*.color.*"))
        return [{"id": name, "stamp_ns": i} for i, name in enumerate(names)]

    def __len__(self) -> int:
        return len(self.frames)

    def close(self) -> None:
        """Nothing stays open between frames."""

    def __enter__(self) -> FolderSource:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def captures(self, skip_failures: bool = False) -> Iterator[Capture | CaptureFailure]:
        """Frames in order, decoded a few ahead on worker threads (OpenCV's PNG decoder releases the GIL).

        With `skip_failures` a frame that cannot be read comes out as a `CaptureFailure`.
        """
        with ThreadPoolExecutor(max_workers=DECODE_THREADS) as pool:
            pending: deque[tuple[str, Future[Capture]]] = deque()
            for index, frame in enumerate(self.frames):
                pending.append((str(frame.get("id", index)), pool.submit(self.read, index, frame)))
                if len(pending) > READ_AHEAD:
                    yield _result(*pending.popleft(), skip_failures)
            while pending:
                yield _result(*pending.popleft(), skip_failures)

    def read(self, index: int, frame: dict) -> Capture:
        frame_id = str(frame["id"])
        color_path = self._find(frame_id, "color", COLOR_SUFFIXES)
        color = image_codec.load_image(color_path, cv2.IMREAD_COLOR, "colour image")
        depth_path = self._find(frame_id, "depth", (".png", ".npy"))
        depth = self._read_depth(depth_path)
        if color.shape[:2] != depth.shape:
            raise InputError(
                depth_path,
                f"colour/depth size mismatch: colour {color.shape[1]}x{color.shape[0]}, "
                f"depth {depth.shape[1]}x{depth.shape[0]}",
            )
        labels_path = self.path / f"{frame_id}.labels.json"
        try:
            return Capture(
                id=frame_id,
                stamp_ns=int(frame.get("stamp_ns", index)),
                color=np.ascontiguousarray(color[:, :, ::-1]),
                depth=depth,
                intrinsics=self.intrinsics,
                T_world_camera=frame.get("T_world_camera"),
                metallic_mask=self._read_mask(frame_id, "metallic", bool),
                instance_mask=self._read_mask(frame_id, "instances", None),
                labels=read_labels(labels_path) if labels_path.exists() else None,
                source_path=str(self.path),
                source_index=index,
            )
        except ValueError as err:
            raise InputError(color_path, str(err)) from None

    def _find(self, frame_id: str, kind: str, suffixes: tuple[str, ...]) -> Path:
        for suffix in suffixes:
            candidate = self.path / f"{frame_id}.{kind}{suffix}"
            if candidate.exists():
                return candidate
        raise InputError(
            self.path / f"{frame_id}.{kind}{suffixes[0]}", f"missing {kind} image of frame {frame_id}"
        )

    def _read_depth(self, path: Path) -> np.ndarray:
        if path.suffix == ".npy":
            try:
                depth = np.load(path)
            except (OSError, ValueError) as err:
                raise InputError(path, f"not a readable .npy array ({err})") from None
            depth = np.squeeze(depth)
            if depth.ndim != 2 or depth.dtype.kind != "f":
                raise InputError(
                    path, f"depth .npy must be HxW float metres, got {depth.shape} {depth.dtype}"
                )
            return image_codec.to_depth_metres(depth, 1.0)
        raw = image_codec.load_image(path, cv2.IMREAD_UNCHANGED, "depth image")
        if raw.dtype != np.uint16 or raw.ndim != 2:
            raise InputError(
                path, f"depth PNG must be single-channel 16-bit, got {raw.dtype} with shape {raw.shape}"
            )
        return image_codec.to_depth_metres(raw, self.depth_scale)

    def _read_mask(self, frame_id: str, kind: str, dtype: type | None) -> np.ndarray | None:
        path = self.path / f"{frame_id}.{kind}.png"
        if not path.exists():
            return None
        mask = image_codec.load_image(path, cv2.IMREAD_UNCHANGED, f"{kind} mask")
        if mask.ndim != 2:
            raise InputError(path, f"{kind} mask must be a single-channel PNG")
        return mask > 0 if dtype is bool else mask


def _result(frame_id: str, future: Future[Capture], skip_failures: bool) -> Capture | CaptureFailure:
    try:
        return future.result()
    except InputError as err:
        if skip_failures:
            return CaptureFailure(frame_id, err)
        raise


def write_folder(
    path: str | Path, captures: Iterable[Capture], depth_format: str = "png", depth_scale: float = 0.001
) -> None:
    """Write captures in the folder layout, atomically as a whole folder.

    `depth_format` "png" stores 16-bit depth at `depth_scale` metres per unit; "npy" stores float32 exactly.
    """
    if depth_format not in ("png", "npy"):
        raise ValueError("depth_format must be 'png' or 'npy'")
    with atomic_path(path) as tmp:
        tmp.mkdir()
        frames, intrinsics = [], None
        for capture in captures:
            if intrinsics is None:
                intrinsics = capture.intrinsics
            elif not capture.intrinsics.same_as(intrinsics):
                raise ValueError("a capture folder holds one camera; the captures' intrinsics differ")
            _write_capture(tmp, capture, depth_format, depth_scale)
            pose = None if capture.T_world_camera is None else capture.T_world_camera.tolist()
            frames.append({"id": capture.id, "stamp_ns": capture.stamp_ns, "T_world_camera": pose})
        if intrinsics is None:
            raise ValueError("no captures to write")
        camera = intrinsics.to_dict() | {"depth_scale": depth_scale}
        (tmp / CAMERA_FILE).write_text(json.dumps(camera, indent=1) + "\n")
        (tmp / FRAMES_FILE).write_text(json.dumps({"frames": frames}, indent=1) + "\n")


def _write_capture(folder: Path, capture: Capture, depth_format: str, depth_scale: float) -> None:
    png_fast = [cv2.IMWRITE_PNG_COMPRESSION, 1]
    cv2.imwrite(str(named_file(folder, capture.id, ".color.png")), capture.color[:, :, ::-1], png_fast)
    if depth_format == "npy":
        np.save(named_file(folder, capture.id, ".depth.npy"), capture.depth.astype(np.float32))
    else:
        units = image_codec.depth_to_units(capture.depth, depth_scale)
        cv2.imwrite(str(named_file(folder, capture.id, ".depth.png")), units, png_fast)
    if capture.metallic_mask is not None:
        metallic = capture.metallic_mask.astype(np.uint8) * 255
        cv2.imwrite(str(named_file(folder, capture.id, ".metallic.png")), metallic)
    if capture.instance_mask is not None:
        ids = capture.instance_mask
        cv2.imwrite(
            str(named_file(folder, capture.id, ".instances.png")),
            ids.astype(np.uint16 if ids.max() > 255 else np.uint8),
        )
    if capture.labels is not None:
        write_labels(named_file(folder, capture.id, ".labels.json"), capture.labels)
