"""Scene generation speed: `tabletop` scenes (6-7 objects, 640x480) per second, labels included.

Usage: .venv/bin/python benchmarks/synth.py [--scenes 40] [--objects all|parametric]
Target: at least 5 scenes/s on the 2-core reference machine. Mesh loading and the per-class stable-pose
and patch analysis happen once per process and are timed separately as warm-up.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from graspctl.synth.generate import SynthOptions, render_scene


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenes", type=int, default=40)
    parser.add_argument("--objects", default="all")
    args = parser.parse_args()
    print(f"{'preset':14s} {'objects':10s} {'scenes':>6s} {'warm-up s':>9s} {'s/scene':>8s} {'scenes/s':>8s}")
    for preset in ("tabletop", "dense", "bin", "single-3view"):
        options = SynthOptions(preset, objects=args.objects)
        start = time.perf_counter()
        for index in range(10):  # every class gets loaded and analysed
            render_scene(options, 10_000 + index)
        warm = time.perf_counter() - start
        start = time.perf_counter()
        objects = sum(len(render_scene(options, index)[0].labels.objects) for index in range(args.scenes))
        elapsed = time.perf_counter() - start
        print(
            f"{preset:14s} {objects / args.scenes:10.1f} {args.scenes:6d} {warm:9.2f} "
            f"{elapsed / args.scenes:8.3f} {args.scenes / elapsed:8.1f}"
        )


if __name__ == "__main__":
    main()
