"""How far graspctl's grasp simulation agrees with ACRONYM's FleX labels on the same Panda grasps.

Usage: .venv/bin/python scripts/acronym_agreement.py [FILE.h5] [--every K] [--jobs N] [--out CSV]

Runs every K-th grasp of the file (default: all 2000 of `../shared/data/acronym`'s) through
`grippers.simulation.shake` (the object alone, gravity off while the fingers close, then a hold and
shakes) and prints accuracy, balanced accuracy and the confusion counts; `--out` writes one row per grasp
(label, our verdict, phase, cause) for looking at the disagreements.
"""

from __future__ import annotations

import argparse
import csv
import sys
import time
from collections import Counter
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from graspctl.io.datasets.acronym import read_acronym  # noqa: E402
from graspctl.reports.simulator_agreement import acronym_agreement  # noqa: E402

DEFAULT = ROOT.parent / "shared" / "data" / "acronym" / "grasps"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("file", nargs="?", type=Path)
    parser.add_argument("--every", type=int, default=1)
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--out", type=Path)
    args = parser.parse_args()
    path = args.file or next(DEFAULT.glob("*.h5"))
    start = time.time()
    every = None if args.every == 1 else list(range(0, read_acronym(path).transforms.shape[0], args.every))
    result = acronym_agreement(path, indices=every, jobs=args.jobs)
    print(f"{path.name}: {result.n} grasps in {time.time() - start:.0f} s")
    print(f"accuracy {result.accuracy:.3f}, balanced accuracy {result.balanced_accuracy:.3f}")
    for name, count in result.confusion.items():
        print(f"  {name}: {count}")
    causes = Counter((row["label"], row["cause"]) for row in result.rows if row["label"] != row["ours"])
    for (label, cause), count in causes.most_common():
        print(f"  disagreement, label {'success' if label else 'failure'}, ours {cause or 'held'}: {count}")
    if args.out:
        with open(args.out, "w", newline="") as handle:
            writer = csv.DictWriter(handle, fieldnames=list(result.rows[0]))
            writer.writeheader()
            writer.writerows(result.rows)


if __name__ == "__main__":
    main()
