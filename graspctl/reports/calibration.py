"""A fixed workload timed on the machine that makes a report, so that the regression gate compares
planning times in units of this machine's speed at that moment rather than in seconds: a CI run that
shares its cores with another process is slower at both, and the ratio holds."""

from __future__ import annotations

import time

import numpy as np
from scipy.spatial import cKDTree

CALIBRATION_REPEATS = 5  # the median of these is the machine's speed at that moment
_POINTS = 20_000


def calibration_workload(rng: np.random.Generator) -> float:
    """What the planners do most: array arithmetic, a k-d tree over a cloud and its queries, a Python loop."""
    points = rng.random((_POINTS, 3))
    tree = cKDTree(points)
    distance, _ = tree.query(points[::4], k=8)
    matrix = rng.random((160, 160))
    product = matrix
    for _ in range(10):
        product = np.tanh(product @ matrix / 160.0)
    total = 0.0
    for value in distance[:, 1][:20_000].tolist():
        total += value * value
    return float(total + product.sum())


def calibration_seconds(repeats: int = CALIBRATION_REPEATS) -> float:
    """The median of `repeats` timings of the fixed workload, in seconds (about 0.05 s on one core of
    the CI machine). The median, not the best: on a machine whose cores other processes share, plans
    run at the share they get most of the time, and the best of a few short timings catches the rare
    moment the others paused."""
    timings = []
    for _ in range(repeats):
        rng = np.random.default_rng(0)
        start = time.perf_counter()
        calibration_workload(rng)
        timings.append(time.perf_counter() - start)
    return float(np.median(timings))
