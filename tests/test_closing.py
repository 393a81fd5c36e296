"""The closing check (grippers.closing) on hand-built scenes whose answers follow from their geometry:
the Panda's jaws around boxes and wedges, in its own base frame (z the approach, the jaws closing
along y) and moved rigidly elsewhere."""

import numpy as np
import pytest
from scipy.spatial import ConvexHull
from scipy.spatial.transform import Rotation

from graspctl.core.meshes import Mesh
from graspctl.grippers.closing import (
    INSIDE,
    NOT_OPPOSING,
    OTHER_FIRST,
    THUMB_ALONE,
    ClosingOptions,
    ClosingScene,
    closing_model,
    opposing,
)
from graspctl.grippers.registry import load_gripper
from graspctl.pipeline.spheres.planner import UNSTEADY, ObjectCloud, close_ranked, shifted_poses
from graspctl.pipeline.spheres.search import RankedPose, SpheresOptions

PAD_Z = 0.105  # along the approach, where the Panda's finger pads are (the TCP lies 0.1034 m out)
PAD_TIP_Z = 0.113  # and where its pads end


def surface(corners: np.ndarray, spacing: float = 0.0015) -> np.ndarray:
    """Points spread over the convex solid with these corners, about one per `spacing` square."""
    hull = ConvexHull(corners)
    mesh = Mesh(corners, hull.simplices.astype(np.int32))
    count = int(mesh.triangle_areas.sum() / spacing**2)
    return mesh.sample_surface(count, np.random.default_rng(1))[0]


def box(low: tuple[float, float, float], high: tuple[float, float, float]) -> np.ndarray:
    corners = np.array(np.meshgrid(*zip(low, high, strict=True), indexing="ij")).reshape(3, -1).T
    return surface(corners)


def wedge(tilt_deg: float, width: float = 0.06, height: float = 0.025) -> np.ndarray:
    """A prism across the jaws whose two touched faces lean by `tilt_deg` from the closing plane's
    normal: `width` wide at its far end, past the pads' tips, narrower towards the hand, so that the
    pads' tips meet the faces' middles (not an edge, where a flat pad may press along its own normal)."""
    far = PAD_TIP_Z + 0.012
    near = far - height
    narrow = width / 2 - height * np.tan(np.radians(tilt_deg))
    corners = [
        (x, y, z)
        for x in (-0.01, 0.01)
        for y, z in ((width / 2, far), (-width / 2, far), (narrow, near), (-narrow, near))
    ]
    return surface(np.array(corners))


@pytest.fixture(scope="module")
def panda():
    return closing_model(load_gripper("panda"))


def test_jaws_close_on_a_box_between_them_at_its_width(panda):
    target = box((-0.015, -0.02, PAD_Z - 0.02), (0.015, 0.02, PAD_Z + 0.03))  # 4 cm across the jaws
    result = panda.close(np.eye(4), ClosingScene(target))
    assert result.holds, result.reason
    assert [f.finger for f in result.on_target] == ["panda_leftfinger", "panda_rightfinger"]
    left, right = result.contacts
    assert abs((left - right)[1]) == pytest.approx(0.04, abs=2 * ClosingOptions().contact_m + 0.001)
    joints = list(result.closed_joints.values())
    assert joints[0] == pytest.approx(joints[1], abs=0.0015)  # a centred box stops both jaws alike
    assert 0.0 < joints[0] < 0.04


def test_the_same_grasp_moved_rigidly_gives_the_same_closing(panda):
    target = box((-0.015, -0.02, PAD_Z - 0.02), (0.015, 0.02, PAD_Z + 0.03))
    motion = np.eye(4)
    motion[:3, :3] = Rotation.from_rotvec([0.5, 1.0, -0.25]).as_matrix()
    motion[:3, 3] = (0.3, -0.2, 0.6)
    here = panda.close(np.eye(4), ClosingScene(target))
    there = panda.close(motion, ClosingScene(target @ motion[:3, :3].T + motion[:3, 3]))
    assert there.holds
    assert there.closed_joints == pytest.approx(here.closed_joints, abs=1e-9)


def test_a_box_wider_than_the_opening_is_inside_the_open_hand(panda):
    target = box((-0.015, -0.05, PAD_Z - 0.02), (0.015, 0.05, PAD_Z + 0.03))  # 10 cm > 8 cm opening
    result = panda.close(np.eye(4), ClosingScene(target))
    assert not result.holds and result.failure == INSIDE and result.inside_open > 0


def test_a_neighbour_between_jaw_and_target_is_met_first(panda):
    target = box((-0.015, -0.015, PAD_Z - 0.02), (0.015, 0.015, PAD_Z + 0.03))
    neighbour = box((-0.01, 0.022, PAD_Z - 0.01), (0.01, 0.03, PAD_Z + 0.01))  # beside the left jaw's way
    result = panda.close(np.eye(4), ClosingScene(target, others={"neighbour": neighbour}))
    assert not result.holds and result.failure == OTHER_FIRST
    assert "neighbour" in result.reason


def test_one_jaw_alone_does_not_hold(panda):
    """A thin plate off to the left jaw's side: the left jaw stops on it, the right one closes on nothing."""
    plate = box((-0.015, 0.012, PAD_Z - 0.02), (0.015, 0.02, PAD_Z + 0.03))
    result = panda.close(np.eye(4), ClosingScene(plate), q_open=np.array([0.04, 0.0]))
    assert not result.holds and result.failure == THUMB_ALONE


@pytest.mark.parametrize(("tilt_deg", "holds"), [(10.0, True), (20.0, True), (35.0, False), (45.0, False)])
def test_a_wedge_holds_only_within_the_friction_cone(panda, tilt_deg, holds):
    """Jaws on faces leaning by the tilt: each contact's normal is that far from the closing direction,
    and friction 0.5 holds up to atan(0.5) = 26.6 degrees."""
    result = panda.close(np.eye(4), ClosingScene(wedge(tilt_deg)))
    assert result.holds is holds, result.reason
    if not holds:
        assert result.failure == NOT_OPPOSING
    for finger in result.on_target:
        leaning = np.degrees(np.arccos(abs(finger.normal[1])))
        assert leaning == pytest.approx(tilt_deg, abs=4.0)


def test_opposition_of_contact_normals():
    limit = np.sin(np.arctan(0.5))
    assert opposing(np.array([[0.0, 1, 0], [0, -1, 0]]), 0.5)  # antipodal
    assert not opposing(np.array([[0.0, 1, 0], [1, 0, 0]]), 0.5)  # square: the bisector is free
    # three normals 120 degrees apart in a plane leave no free direction
    angles = np.radians([0, 120, 240])
    assert opposing(np.column_stack([np.cos(angles), np.sin(angles), np.zeros(3)]), 0.5)
    # two normals each leaning by a from antipodal: free exactly when sin(a) exceeds the limit
    for lean_deg, expected in ((20.0, True), (30.0, False)):
        a = np.radians(lean_deg)
        normals = np.array([[np.cos(a), np.sin(a), 0.0], [-np.cos(a), np.sin(a), 0.0]])
        assert opposing(normals, 0.5) is expected
        assert bool(np.sin(a) <= limit) is expected


def test_shifted_poses_move_along_the_poses_own_axes():
    pose = np.eye(4)
    pose[:3, :3] = Rotation.from_rotvec([0.0, 0.0, np.pi / 2]).as_matrix()  # x along world y
    pose[:3, 3] = (0.1, 0.2, 0.3)
    moves = np.array([p[:3, 3] for p in shifted_poses(pose, 0.003)]) - pose[:3, 3]
    expected = [(0, -0.003, 0), (0, 0.003, 0), (0.003, 0, 0), (-0.003, 0, 0), (0, 0, -0.003), (0, 0, 0.003)]
    assert moves == pytest.approx(np.array(expected), abs=1e-12)
    assert all(np.array_equal(p[:3, :3], pose[:3, :3]) for p in shifted_poses(pose, 0.003))


def test_the_closing_stage_passes_over_a_pose_that_holds_by_its_pad_tips_alone(panda):
    """A box whose underside the pads overlap by 1 mm at the first pose: the jaws hold it there, and at
    the pose shifted 3 mm forward or sideways, but 3 mm back the pads pass 2 mm below it, beyond
    touching (5 of 6 shifts);
    15 mm further in they hold it at every shift. Asked for all six, the stage takes the second pose;
    asked for none, the first; with only the first, it takes that one as the steadiest there is."""
    target = box((-0.01, -0.02, PAD_TIP_Z - 0.001), (0.01, 0.02, PAD_TIP_Z + 0.03))
    cloud = ObjectCloud("box", target, None, "hand-built", dense_points=target)
    tips, deep = np.eye(4), np.eye(4)
    deep[2, 3] = 0.015
    ranked = [RankedPose(tips, {"total": 2.0}), RankedPose(deep, {"total": 1.0})]
    steady = close_ranked(panda, cloud, ranked, SpheresOptions(close_shifts_held=6))
    assert steady.pose is ranked[1] and steady.shifts_held == 6 and steady.tried == 2
    assert steady.failures == {UNSTEADY: 1}
    first = close_ranked(panda, cloud, ranked, SpheresOptions(close_shifts_held=0))
    assert first.pose is ranked[0] and first.tried == 1 and first.shifts_held is None and first.failures == {}
    alone = close_ranked(panda, cloud, ranked[:1], SpheresOptions(close_shifts_held=6))
    assert alone.pose is ranked[0] and alone.shifts_held == 5 and alone.failures == {}
