"""Shared fixtures: the real-data folder and a synthetic RGB-D capture generator."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from graspctl.core.camera import CameraIntrinsics
from graspctl.core.capture import Capture
from graspctl.core.transforms import make_transform

SHARED_DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data"


def shared_data(*parts: str) -> Path:
    """A path inside ../shared/data; the test is skipped, with the reason, only when the folder is absent."""
    if not SHARED_DATA.is_dir():
        pytest.skip(f"real test data folder {SHARED_DATA} is not present")
    path = SHARED_DATA.joinpath(*parts)
    assert path.exists(), f"{path} is missing from the shared data"
    return path


D435 = CameraIntrinsics.from_focal(640, 480, 615.0, 615.5, 320.5, 240.25)


def synthetic_capture(
    index: int, rng: np.random.Generator, intrinsics: CameraIntrinsics = D435, with_pose: bool = True
) -> Capture:
    """A table plane with a box on it, textured colour, a few invalid depth pixels and a world pose."""
    h, w = intrinsics.height, intrinsics.width
    rows, cols = np.indices((h, w))
    depth = (0.6 + 0.0004 * rows + 0.0001 * cols + 0.002 * index).astype(np.float32)
    depth[150:300, 200:380] -= 0.08
    depth[rng.random((h, w)) < 0.02] = np.nan
    color = np.stack(
        [cols * 255 // w, rows * 255 // h, 128 + 60 * np.sin(cols / 23.0) + rng.integers(-4, 5, (h, w))],
        axis=-1,
    ).astype(np.uint8)
    pose = make_transform(np.diag([1.0, -1.0, -1.0]), [0.1 * index, 0.0, 1.0]) if with_pose else None
    return Capture(
        id=f"{index:06d}",
        stamp_ns=1_700_000_000_000_000_000 + index * 33_333_333,
        color=color,
        depth=depth,
        intrinsics=intrinsics,
        T_world_camera=pose,
    )


@pytest.fixture
def captures() -> list[Capture]:
    rng = np.random.default_rng(7)
    return [synthetic_capture(i, rng) for i in range(3)]
