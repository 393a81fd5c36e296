"""Grasps drawn on the capture's colour image: fingertip footprints and their closing line, cup rims,
magnet points and the approach, green when the ground-truth check passed and red when it did not."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import numpy.typing as npt
import pandas as pd

from graspctl.core.capture import Capture
from graspctl.core.grasp import Grasp
from graspctl.grippers.spec import GripperSpec
from graspctl.io.source_base import every_capture

GOOD, BAD = (40, 200, 60), (230, 40, 40)


def _pixels(capture: Capture, points: npt.ArrayLike) -> np.ndarray:
    points = np.asarray(points, dtype=float).reshape(-1, 3)
    return np.rint(capture.intrinsics.project(points)).astype(np.int32)


def draw_grasp(image: np.ndarray, capture: Capture, grasp: Grasp, gripper: GripperSpec, valid: bool) -> None:
    """Draws in place on an RGB image."""
    color = GOOD if valid else BAD
    axis, binormal, approach = grasp.rotation.T
    if grasp.modality == "two_finger":
        length, thickness = gripper.fingertip_size_m
        half = (grasp.opening_m or gripper.max_opening_m) / 2 + thickness / 2
        for side in (1.0, -1.0):
            centre = grasp.position + side * half * binormal
            corners = [
                centre + a * length / 2 * axis + b * thickness / 2 * binormal
                for a, b in ((-1, -1), (1, -1), (1, 1), (-1, 1))
            ]
            cv2.polylines(image, [_pixels(capture, np.array(corners))], True, color, 2)
        ends = _pixels(capture, [grasp.position - half * binormal, grasp.position + half * binormal])
        cv2.line(image, tuple(ends[0]), tuple(ends[1]), color, 1)
    elif grasp.modality in ("suction", "double_suction", "double_object_suction"):
        radius = gripper.cup_diameters_m[0] / 2 if gripper.cup_diameters_m else 0.01
        angles = np.linspace(0, 2 * np.pi, 25)
        for cup in grasp.contacts if len(grasp.contacts) else grasp.position[None]:
            rim = cup + radius * (np.cos(angles)[:, None] * axis + np.sin(angles)[:, None] * binormal)
            cv2.polylines(image, [_pixels(capture, rim)], True, color, 2)
    else:
        centre = tuple(_pixels(capture, grasp.position)[0])
        cv2.drawMarker(image, centre, color, cv2.MARKER_SQUARE, 12, 2)
    start, end = _pixels(capture, [grasp.position - 0.06 * approach, grasp.position])
    cv2.arrowedLine(image, tuple(start), tuple(end), color, 2, tipLength=0.25)


def overlay_png(
    capture: Capture, grasp: Grasp | None, gripper: GripperSpec, valid: bool, caption: str
) -> bytes:
    image = capture.color.copy()
    if grasp is not None:
        draw_grasp(image, capture, grasp, gripper, valid)
    cv2.rectangle(image, (0, 0), (image.shape[1], 22), (0, 0, 0), -1)
    cv2.putText(image, caption[:90], (6, 16), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (255, 255, 255), 1, cv2.LINE_AA)
    ok, encoded = cv2.imencode(".png", image[:, :, ::-1])
    if not ok:
        raise ValueError("overlay does not encode")
    return encoded.tobytes()


def best_and_worst(captures: pd.DataFrame, labels_source: Path) -> dict[str, bytes]:
    """Overlays of the best (valid, highest score) and worst (failed) capture of each planner x gripper
    x detections group of the `grasp_captures` table, drawn on the images of `labels_source`."""
    from graspctl.grippers.registry import load_gripper
    from graspctl.io.grasp_json import read_grasps
    from graspctl.io.sources import open_captures

    chosen: dict[str, tuple[str, dict]] = {}
    for key, group in captures.groupby(["planner", "gripper", "detections"], sort=True):
        planned = group[group["file"].notna()]
        name = "_".join(map(str, key))
        good = planned[planned["valid"]]
        if len(good):
            chosen[f"overlay_{name}_best"] = (
                "best",
                good.sort_values("score", ascending=False).iloc[0].to_dict(),
            )
        bad = planned[~planned["valid"].astype(bool)]
        if len(bad):
            chosen[f"overlay_{name}_worst"] = ("worst", bad.sort_values("score").iloc[0].to_dict())
    wanted = {row["capture"] for _, row in chosen.values()}
    images: dict[str, Capture] = {}
    source = open_captures(labels_source)
    try:
        for capture in every_capture(source):
            if capture.id in wanted:
                images[capture.id] = capture
            if len(images) == len(wanted):
                break
    finally:
        source.close()
    figures = {}
    for name, (which, row) in chosen.items():
        shown = images.get(row["capture"])
        if shown is None:
            continue
        plan = read_grasps(Path(row["file"]))
        caption = f"{which}: {row['capture']} {row['modality']} - {row['reason']}"
        figures[name] = overlay_png(shown, plan.best, load_gripper(plan.gripper), bool(row["valid"]), caption)
    return figures
