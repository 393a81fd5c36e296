"""ACRONYM's Panda grasps (../shared/data/acronym): the reader against the file's known content, the
gripper frame checked against the mesh itself (ACRONYM keeps only grasps whose open gripper is clear of
the object), and the shake test on a few of its grasps."""

from __future__ import annotations

import numpy as np
import pytest

from graspctl.core.meshes import Mesh
from graspctl.errors import InputError
from graspctl.grippers.closing import closing_model
from graspctl.grippers.registry import load_gripper
from graspctl.io.datasets.acronym import read_acronym
from graspctl.io.mesh_files import read_mesh
from graspctl.reports.simulator_agreement import ACRONYM_TO_HAND, acronym_agreement, agreement
from tests.conftest import shared_data


@pytest.fixture(scope="module")
def grasps():
    return read_acronym(next(shared_data("acronym", "grasps").glob("*.h5")))


def test_the_file_holds_2000_labelled_panda_grasps_on_a_scaled_table(grasps):
    assert grasps.transforms.shape == (2000, 4, 4) and grasps.success.sum() == 1559
    assert grasps.gripper == "panda" and grasps.opening_per_finger_m == 0.04
    assert grasps.mass_kg == pytest.approx(0.1015140097) and grasps.friction == 1.0
    vertices, _ = read_mesh(grasps.mesh)
    extent = (vertices * grasps.scale).max(axis=0) - (vertices * grasps.scale).min(axis=0)
    assert extent == pytest.approx([0.157, 0.138, 0.199], abs=0.001)


def test_the_open_panda_is_clear_of_the_mesh_in_acronyms_frame_turned_a_quarter(grasps):
    """Posed as ACRONYM's frame turned a quarter about z, no open gripper of 50 grasps holds a surface
    point deeper than 1 mm in its collision bodies; posed in ACRONYM's frame as it is, most do."""
    model = closing_model(load_gripper("panda"))
    vertices, triangles = read_mesh(grasps.mesh)
    points = Mesh(vertices * grasps.scale, triangles).sample_surface(20000, np.random.default_rng(0))[0]
    placements = model.placements(model.q_open)

    def overlaps(pose: np.ndarray) -> bool:
        local = (points - pose[:3, 3]) @ pose[:3, :3]
        for body, placement in zip(model.bodies, placements, strict=True):
            inner = (local - placement[:3, 3]) @ placement[:3, :3]
            if (body.signed(inner, 0.01) < -0.001).any():
                return True
        return False

    chosen = range(0, 2000, 40)
    assert not any(overlaps(grasps.transforms[k] @ ACRONYM_TO_HAND) for k in chosen)
    assert np.mean([overlaps(grasps.transforms[k]) for k in chosen]) > 0.5


def test_the_shake_test_runs_acronyms_grasps_and_counts_its_agreement(grasps):
    result = acronym_agreement(grasps.path, indices=[0, 100, 600, 1300])
    assert result.n == 4 and [r["grasp"] for r in result.rows] == [0, 100, 600, 1300]
    assert all(r["label"] == bool(grasps.success[r["grasp"]]) for r in result.rows)
    counts = result.confusion
    assert sum(counts.values()) == 4
    assert result.accuracy == (counts["both_succeed"] + counts["both_fail"]) / 4


def test_agreement_counts_by_hand():
    rows = [{"label": a, "ours": b} for a, b in [(True, True), (True, False), (False, False), (True, True)]]
    result = agreement(rows)
    assert result.accuracy == 0.75 and result.balanced_accuracy == pytest.approx((2 / 3 + 1) / 2)
    assert result.confusion == {
        "both_succeed": 2,
        "both_fail": 1,
        "label_succeeds_ours_fails": 1,
        "label_fails_ours_succeeds": 0,
    }


def test_a_file_that_is_not_acronyms_is_refused_by_name(tmp_path):
    import h5py

    path = tmp_path / "other.h5"
    with h5py.File(path, "w") as handle:
        handle["grasps/transforms"] = np.zeros((3, 4, 4))
    with pytest.raises(InputError, match=r"other\.h5: not an ACRONYM grasp file"):
        read_acronym(path)
    (tmp_path / "text.h5").write_text("not hdf5")
    with pytest.raises(InputError, match="not a readable HDF5 file"):
        read_acronym(tmp_path / "text.h5")
