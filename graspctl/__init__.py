"""graspctl: grasp planning over recorded RGB-D data."""

import os
from importlib.metadata import PackageNotFoundError, version

# Idle OpenMP threads (torch's) sleep instead of spinning: between two network passes a spinning thread
# holds a core that the numpy and OpenCV stages around the network need (a capture's segmentation takes
# a third longer on 2 cores). Read when torch first loads; a value the user set is kept.
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

try:
    __version__ = version("graspctl")
except PackageNotFoundError:  # running from a source tree that was never installed
    __version__ = "0.0.0"
