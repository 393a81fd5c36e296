"""A small /tf buffer: enough to give each capture its `T_world_camera` from a recorded frame chain."""

from __future__ import annotations

import bisect
from collections import defaultdict

import numpy as np

from graspctl.core.transforms import invert


class TfTree:
    """Static and time-stamped transforms between named frames.

    A dynamic edge is looked up at the sample nearest in time; a chain is composed along the unique path
    of the tree, walking edges forwards or backwards as needed.
    """

    def __init__(self) -> None:
        self._static: dict[tuple[str, str], np.ndarray] = {}
        self._stamps: dict[tuple[str, str], list[int]] = defaultdict(list)
        self._values: dict[tuple[str, str], list[np.ndarray]] = defaultdict(list)
        self._parent: dict[str, str] = {}

    def add(self, parent: str, child: str, stamp_ns: int, transform: np.ndarray, static: bool) -> None:
        self._parent[child] = parent
        key = (parent, child)
        if static:
            self._static[key] = transform
            return
        stamps = self._stamps[key]
        index = bisect.bisect(stamps, stamp_ns)
        stamps.insert(index, stamp_ns)
        self._values[key].insert(index, transform)

    def __bool__(self) -> bool:
        return bool(self._parent)

    def root_of(self, frame: str) -> str:
        seen = {frame}
        while frame in self._parent:
            frame = self._parent[frame]
            if frame in seen:
                break
            seen.add(frame)
        return frame

    def knows(self, frame: str) -> bool:
        return frame in self._parent or frame in self._parent.values()

    def lookup(self, target: str, source: str, stamp_ns: int) -> np.ndarray | None:
        """T_target_source (maps source-frame points into target) at `stamp_ns`, or None without a chain."""
        up_source = self._ancestors(source)
        up_target = self._ancestors(target)
        common = next((f for f in up_source if f in set(up_target)), None)
        if common is None:
            return None
        T_common_source = np.eye(4)
        for child in up_source[: up_source.index(common)]:
            T_common_source = self._edge(self._parent[child], child, stamp_ns) @ T_common_source
        T_common_target = np.eye(4)
        for child in up_target[: up_target.index(common)]:
            T_common_target = self._edge(self._parent[child], child, stamp_ns) @ T_common_target
        return invert(T_common_target) @ T_common_source

    def _ancestors(self, frame: str) -> list[str]:
        chain = [frame]
        while chain[-1] in self._parent and self._parent[chain[-1]] not in chain:
            chain.append(self._parent[chain[-1]])
        return chain

    def _edge(self, parent: str, child: str, stamp_ns: int) -> np.ndarray:
        key = (parent, child)
        if key in self._static:
            return self._static[key]
        stamps = self._stamps[key]
        index = bisect.bisect(stamps, stamp_ns)
        if index == len(stamps) or (index > 0 and stamp_ns - stamps[index - 1] <= stamps[index] - stamp_ns):
            index -= 1
        return self._values[key][index]
