"""graspctl: grasp planning over recorded RGB-D data."""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("graspctl")
except PackageNotFoundError:  # running from a source tree that was never installed
    __version__ = "0.0.0"
