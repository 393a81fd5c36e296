"""Read throughput of every capture container: 200 synthetic 640x480 RGB-D frames each.

Usage: .venv/bin/python benchmarks/io.py [--frames 200]
Prints frames/s per container (target: at least 100 for folders and MCAP on the 2-core reference machine).
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from graspctl.io.bag_writer import BagWriteOptions, write_mcap, write_rosbag1, write_rosbag2
from graspctl.io.folder import write_folder
from graspctl.io.sources import open_captures
from tests.conftest import synthetic_capture


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=200)
    args = parser.parse_args()
    rng = np.random.default_rng(0)
    frames = [synthetic_capture(i, rng) for i in range(args.frames)]
    containers = {
        "folder (png depth)": lambda p: write_folder(p, frames),
        "folder (npy depth)": lambda p: write_folder(p, frames, depth_format="npy"),
        "mcap": lambda p: write_mcap(p.with_suffix(".mcap"), frames),
        "mcap (jpeg + compressedDepth)": lambda p: write_mcap(
            p.with_suffix(".mcap"),
            frames,
            BagWriteOptions(color_format="jpeg", depth_format="compressedDepth"),
        ),
        "rosbag2 mcap": lambda p: write_rosbag2(p, frames),
        "rosbag2 sqlite3": lambda p: write_rosbag2(p, frames, storage="sqlite3"),
        "rosbag1": lambda p: write_rosbag1(p.with_suffix(".bag"), frames),
    }
    print(f"{'container':32s} {'frames':>6s} {'read s':>8s} {'frames/s':>9s} {'MB':>7s}")
    with tempfile.TemporaryDirectory() as tmp:
        for i, (name, write) in enumerate(containers.items()):
            base = Path(tmp) / f"c{i}"
            write(base)
            path = next(Path(tmp).glob(f"c{i}*"))
            size = sum(f.stat().st_size for f in ([path] if path.is_file() else path.rglob("*")))
            start = time.perf_counter()
            count = sum(1 for _ in open_captures(path).captures())
            elapsed = time.perf_counter() - start
            assert count == len(frames), f"{name}: read {count} of {len(frames)} frames"
            print(f"{name:32s} {count:6d} {elapsed:8.2f} {count / elapsed:9.1f} {size / 1e6:7.1f}")


if __name__ == "__main__":
    main()
