"""Segmentation time per 640x480 capture: synthetic tabletop, dense and bin scenes, the real YCB-Video frame;
the geometric module and the learned segmenter (`--method net`: network, full-resolution masks, cuboids).

Usage: .venv/bin/python benchmarks/segment.py [--scenes 20] [--methods geometric,net]
Target: at most 0.3 s per capture (geometric) and 0.2 s (net) on the 2-core reference machine.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from graspctl.core.capture import Capture
from graspctl.io.sources import open_captures
from graspctl.pipeline.instances.segmenter import NetSegmenter
from graspctl.pipeline.segmentation import Segmentation, segment
from graspctl.synth.generate import SynthOptions, render_scene

YCB_VIDEO = Path(__file__).resolve().parents[2] / "shared" / "data" / "ycb-video"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenes", type=int, default=20)
    parser.add_argument("--methods", default="geometric,net")
    args = parser.parse_args()
    methods: dict[str, Callable[[Capture], Segmentation]] = {}
    for method in args.methods.split(","):
        if method == "net":
            methods[method] = NetSegmenter().segment
        elif method == "geometric":
            methods[method] = segment
    inputs = {
        p: [render_scene(SynthOptions(p), i)[0] for i in range(args.scenes)]
        for p in ("tabletop", "dense", "bin")
    }
    if YCB_VIDEO.is_dir():
        inputs["ycb-video (real)"] = list(open_captures(YCB_VIDEO).captures()) * 5
    print(f"{'input':18s} {'method':10s} {'captures':>8s} {'median s':>9s} {'p95 s':>7s} {'objects':>8s}")
    for method, run in methods.items():
        run(inputs["tabletop"][0])  # warm-up
        for name, captures in inputs.items():
            times, found = [], []
            for capture in captures:
                start = time.perf_counter()
                found.append(len(run(capture).detections))
                times.append(time.perf_counter() - start)
            print(
                f"{name:18s} {method:10s} {len(captures):8d} {np.median(times):9.3f} "
                f"{np.percentile(times, 95):7.3f} {np.mean(found):8.1f}"
            )


if __name__ == "__main__":
    main()
