"""CPU time per simulated grasp (`grippers.simulation.execute`) in the bundled dense scene: every labelled
object a free body at its labelled pose and mass, and for each object a Panda pinch straight down over
its cuboid's centre, the jaws across its narrower side, the pads 2 cm below its top.

Usage: .venv/bin/python benchmarks/physics.py [--scene DIR] (the bundled dense scene has 6 objects; one of
10: graspctl synth --preset dense --count 1 --per-scene 10 --seed 4242 -o DIR)
Target: at most 2 s of CPU per simulated grasp for a 10-object scene on the 2-core reference machine.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from graspctl.core.transforms import make_transform, transform_points
from graspctl.grippers.closing import closing_model
from graspctl.grippers.registry import load_gripper
from graspctl.grippers.simulation import execute
from graspctl.reports.evaluate import load_ground_truth
from graspctl.reports.physical_scene import physical_scene

DEMO = Path(__file__).resolve().parents[1] / "graspctl" / "data" / "demo" / "dense"
PAD_Z = 0.105  # along the Panda's approach, the middle of its finger pads


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scene", type=Path, default=DEMO)
    args = parser.parse_args()
    truth = load_ground_truth(args.scene)
    ground = truth.by_capture[sorted(truth.by_capture)[0]]
    scene = physical_scene(ground.labels, truth.mesh_root)  # decompositions are cached: run it twice
    objects = scene.objects
    model = closing_model(load_gripper("panda"))
    print(f"scene {ground.capture_id}: {len(objects)} objects")
    times = []
    for obj in objects:
        vertices = np.concatenate([transform_points(obj.pose, part) for part in obj.parts])
        centre = (vertices.min(axis=0) + vertices.max(axis=0)) / 2
        spread = vertices[:, :2] - centre[:2]
        axes = np.linalg.svd(spread, full_matrices=False)[2]  # the object's horizontal axes, longer first
        across = np.append(axes[1], 0.0)  # the jaws close across the narrower side
        down = np.array([0.0, 0.0, -1.0])
        rotation = np.column_stack([np.cross(across, down), across, down])
        top = float(vertices[:, 2].max())
        pose = make_transform(rotation, np.append(centre[:2], top - 0.02 + PAD_Z))
        clock = time.process_time()
        end = execute(model, pose, objects, obj.name, statics=tuple(scene.statics))
        times.append(time.process_time() - clock)
        print(f"{obj.name:>4s}  held={end.held!s:5s} cause={end.cause!s:32s} cpu {times[-1]:.2f} s")
    print(f"CPU per simulated grasp: median {statistics.median(times):.2f} s, most {max(times):.2f} s")


if __name__ == "__main__":
    main()
