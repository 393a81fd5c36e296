"""Registration time per object on the six real three-view sets (about 100k points per view), with reading;
with --synthetic N, pose errors on N single-3view scenes whose camera poses are perturbed by 5 degrees and
2 cm, and on N with no poses given, and the object cloud's mean distance to the true mesh.

Usage: .venv/bin/python benchmarks/register.py [--synthetic 20]
Target: at most 1 s per object on the 2-core reference machine; within 1 degree and 3 mm on synthetic views.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np
from scipy.spatial.transform import Rotation

from graspctl.io.threeview import find_sets, read_three_view
from graspctl.pipeline.registration import RegistrationFailed, ViewSet, register, views_from_captures
from graspctl.synth.catalog import parametric_classes
from graspctl.synth.generate import SynthOptions, render_scene

DATA = Path(__file__).resolve().parents[2] / "shared" / "data" / "sorour-3view"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--synthetic", type=int, default=0)
    args = parser.parse_args()
    real()
    if args.synthetic:
        synthetic(args.synthetic)


def real() -> None:
    register(ViewSet("warm-up", *_views("banana")))
    header = f"{'object':18s} {'read s':>7s} {'register s':>10s} {'total s':>8s}"
    print(f"{header}  RMSE mm raw -> refined (per view pair)")
    for name in find_sets(DATA):
        start = time.perf_counter()
        views = _views(name)
        read = time.perf_counter() - start
        result = register(ViewSet(name, *views))
        total = time.perf_counter() - start
        rmse = ", ".join(f"{e.initial_rmse_m * 1e3:.2f}->{e.inlier_rmse_m * 1e3:.2f}" for e in result.edges)
        print(f"{name:18s} {read:7.2f} {total - read:10.2f} {total:8.2f}  {rmse}")


def synthetic(count: int) -> None:
    rng = np.random.default_rng(0)
    options = SynthOptions("single-3view", seed=1)
    catalog = {**parametric_classes(), **options.ycb()}
    print(
        f"\n{'synthetic poses':16s} {'sets':>4s} {'within 1 deg/3 mm':>17s} {'rot median/max deg':>19s} "
        f"{'trans median/max mm':>20s} {'mesh mean/max mm':>17s} {'s/set':>6s}"
    )
    for mode in ("perturbed", "none"):
        rotation, translation, good, times, distances = [], [], 0, [], []
        for index in range(count):
            captures = render_scene(options, index)
            views = views_from_captures(f"s{index}", captures, use_poses=mode == "perturbed")
            truth = np.array([np.linalg.inv(captures[0].T_world_camera) @ c.T_world_camera for c in captures])
            if mode == "perturbed":
                for k in range(1, len(captures)):
                    nudge = np.eye(4)
                    nudge[:3, :3] = Rotation.from_rotvec(
                        _unit(rng.normal(size=3)) * np.radians(5)
                    ).as_matrix()
                    nudge[:3, 3] = _unit(rng.normal(size=3)) * 0.02
                    views.T_ref_view[k] = views.T_ref_view[k] @ nudge
            start = time.perf_counter()
            try:
                result = register(views, allow_poor=True)
            except RegistrationFailed:
                continue
            times.append(time.perf_counter() - start)
            errors = [np.linalg.inv(t) @ e for t, e in zip(truth[1:], result.T_ref_view[1:], strict=True)]
            angles = [np.degrees(np.arccos(np.clip((np.trace(e[:3, :3]) - 1) / 2, -1, 1))) for e in errors]
            shifts = [np.linalg.norm(e[:3, 3]) * 1e3 for e in errors]
            rotation += angles
            translation += shifts
            good += all(a < 1 and t < 3 for a, t in zip(angles, shifts, strict=True))
            distances.append(_mesh_distance(result.object_cloud.points, captures[0], catalog) * 1e3)
        print(
            f"{mode:16s} {count:4d} {good:17d} {np.median(rotation):9.2f}/{np.max(rotation):<9.2f} "
            f"{np.median(translation):10.1f}/{np.max(translation):<9.1f} "
            f"{np.mean(distances):8.2f}/{np.max(distances):<8.2f} {np.mean(times):6.2f}"
        )


def _mesh_distance(points: np.ndarray, reference, catalog) -> float:
    """Mean distance of the object cloud (reference camera frame) to the object's true mesh."""
    import open3d as o3d

    label = reference.labels.objects[0]
    mesh = catalog[label.class_name].mesh
    scene = o3d.t.geometry.RaycastingScene()
    moved = mesh.vertices @ label.pose[:3, :3].T + label.pose[:3, 3]
    scene.add_triangles(moved.astype(np.float32), mesh.triangles.astype(np.uint32))
    return float(scene.compute_distance(o3d.core.Tensor(points.astype(np.float32))).numpy().mean())


def _unit(vector: np.ndarray) -> np.ndarray:
    return vector / np.linalg.norm(vector)


def _views(name: str):
    views = read_three_view(DATA, name)
    return views.views, views.T_ref_view, views.reference_view


if __name__ == "__main__":
    main()
