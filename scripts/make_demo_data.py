"""Regenerate the bundled demo capture folder (graspctl/data/demo/tabletop): two 640x480 frames of a table
with three boxes, seen from a camera 0.7 m above it. Deterministic; run it only to change the demo data."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from graspctl.core.camera import CameraIntrinsics
from graspctl.core.capture import Capture
from graspctl.core.transforms import make_transform
from graspctl.io.folder import write_folder

OUT = Path(__file__).resolve().parents[1] / "graspctl" / "data" / "demo" / "tabletop"
CAMERA = CameraIntrinsics.from_focal(640, 480, 615.0, 615.0, 320.0, 240.0)
BOXES = [  # pixel rectangle (row0, row1, col0, col1), height above the table in metres, RGB
    ((140, 260, 150, 260), 0.06, (200, 60, 40)),
    ((250, 360, 330, 420), 0.10, (40, 90, 200)),
    ((120, 200, 420, 520), 0.03, (230, 200, 40)),
]


def frame(index: int) -> Capture:
    table_distance = 0.70 + 0.01 * index
    depth = np.full((CAMERA.height, CAMERA.width), table_distance, np.float32)
    rows, cols = np.indices(depth.shape)
    color = np.stack([90 + cols // 16, 110 + rows // 16, np.full_like(rows, 80)], axis=-1).astype(np.uint8)
    for (r0, r1, c0, c1), height, rgb in BOXES:
        depth[r0:r1, c0:c1] = table_distance - height
        color[r0:r1, c0:c1] = rgb
    depth[:4] = np.nan  # the sensor's dead rows at the top edge
    T_world_camera = make_transform(np.diag([1.0, -1.0, -1.0]), [0.0, 0.0, table_distance])
    return Capture(f"{index:06d}", index * 33_333_333, color, depth, CAMERA, T_world_camera)


if __name__ == "__main__":
    write_folder(OUT, [frame(i) for i in range(2)])
    print(f"wrote {OUT}")
