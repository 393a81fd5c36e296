"""Colour/depth pairing by stamp and /tf chain lookup, on hand-made timelines."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from graspctl.core.transforms import invert, make_transform
from graspctl.io.pairing import PairingStats, Stamped, pair_by_stamp
from graspctl.io.tf_tree import TfTree

MS = 1_000_000


def _events(colors, depths):
    events = [("color", Stamped(t * MS, f"c{t}")) for t in colors] + [
        ("depth", Stamped(t * MS, f"d{t}")) for t in depths
    ]
    return sorted(events, key=lambda e: e[1].stamp_ns)


def test_nearest_depth_within_tolerance_and_counts_of_the_rest():
    colors = [0, 33, 66, 100, 133]
    depths = [2, 31, 90, 134, 300]  # 66 has no depth within 20 ms; 90 and 300 stay unused
    stats = PairingStats()
    pairs = [(c.item, d.item) for c, d in pair_by_stamp(_events(colors, depths), 20 * MS, stats)]
    assert pairs == [("c0", "d2"), ("c33", "d31"), ("c100", "d90"), ("c133", "d134")]
    assert (stats.paired, stats.unpaired_color, stats.unpaired_depth) == (4, 1, 1)


def test_each_depth_frame_is_used_once():
    stats = PairingStats()
    pairs = list(pair_by_stamp(_events([0, 5], [3]), 20 * MS, stats))
    assert len(pairs) == 1 and pairs[0][0].item == "c0"
    assert stats.unpaired_color == 1


def test_tf_chain_composes_static_and_dynamic_edges():
    tree = TfTree()
    T_world_base = make_transform(Rotation.from_euler("z", 90, degrees=True).as_matrix(), [1, 0, 0])
    tree.add("world", "base", 0, T_world_base, static=True)
    for stamp, x in ((0, 0.0), (100, 1.0)):
        tree.add("base", "camera", stamp, make_transform(np.eye(3), [x, 0, 0]), static=False)
    tree.add("base", "tool", 0, make_transform(np.eye(3), [0, 0, 2]), static=True)
    assert tree.root_of("camera") == "world"
    at_90 = tree.lookup("world", "camera", 90)
    assert np.allclose(at_90[:3, 3], [1, 1, 0])  # nearest sample (x = 1) rotated by 90 degrees about z
    assert np.allclose(tree.lookup("camera", "world", 10), invert(tree.lookup("world", "camera", 10)))
    assert np.allclose(tree.lookup("tool", "camera", 0)[:3, 3], [0, 0, -2])
    assert tree.lookup("world", "elsewhere", 0) is None
