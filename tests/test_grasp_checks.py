"""The ground-truth grasp checks of `graspctl evaluate` on a crafted scene whose answers follow from its
geometry: a 5 x 8 x 10 cm box standing on a table 1 m below a camera that looks straight down."""

from __future__ import annotations

import numpy as np
import pytest

from graspctl.core.cuboid import Cuboid
from graspctl.core.grasp import Grasp
from graspctl.core.labels import ObjectLabel, SceneLabels
from graspctl.core.transforms import make_transform
from graspctl.grippers.registry import load_gripper
from graspctl.reports.grasp_checks import CheckOptions, GroundTruthScene, check_grasp

HCG = load_gripper("hcg")
TABLE = np.array([0.0, 0.0, -1.0, 1.0])  # z = 1 in the camera frame, normal towards the camera


def _label(object_id: str, extents, centre, metallic=False) -> ObjectLabel:
    centre = np.asarray(centre, float)
    cuboid = Cuboid.from_pose_extents(np.eye(3), centre, np.asarray(extents, float))
    return ObjectLabel(object_id, "box", make_transform(np.eye(3), centre), metallic=metallic, cuboid=cuboid)


def _scene(*labels: ObjectLabel) -> GroundTruthScene:
    return GroundTruthScene(SceneLabels(list(labels), table_plane=TABLE), None)


BOX = _label("box", (0.05, 0.08, 0.1), (0, 0, 0.95))


def _yaw(degrees: float) -> np.ndarray:
    """Grasp frame [axis, binormal, approach] with the approach straight down (+z) and the binormal
    `degrees` from the camera x axis."""
    a = np.radians(degrees)
    binormal = np.array([np.cos(a), np.sin(a), 0.0])
    approach = np.array([0.0, 0, 1])
    return np.column_stack([np.cross(binormal, approach), binormal, approach])


def _pinch(degrees=0.0, opening=0.05, position=(0, 0, 0.925)) -> Grasp:
    return Grasp("box", "two_finger", np.asarray(position, float), _yaw(degrees), 1.0, opening_m=opening)


def _cup(position, modality="suction", contacts=None) -> Grasp:
    contacts = np.asarray(position, float)[None] if contacts is None else np.asarray(contacts, float)
    return Grasp("box", modality, np.asarray(position, float), _yaw(0), 1.0, contacts=contacts)


def _check(grasp, scene, gripper=HCG):
    return check_grasp(grasp, scene, gripper, CheckOptions())


def test_pinch_across_the_narrow_side_is_antipodal():
    verdict = _check(_pinch(), _scene(BOX))
    assert verdict.valid and verdict.target == "box"


def test_fingers_opened_too_little_hit_the_box_on_the_way_down():
    verdict = _check(_pinch(degrees=90), _scene(BOX))  # across the 8 cm side, opened to 5 + 1 cm
    assert not verdict.valid and "on the way down" in verdict.reason


def test_closing_across_a_diagonal_leaves_the_friction_cone():
    # closing 35 degrees off the face normal: beyond atan(0.5) = 26.6 degrees
    opening = 0.05 * np.cos(np.radians(35)) + 0.08 * np.sin(np.radians(35))
    verdict = _check(_pinch(degrees=35, opening=opening + 0.002), _scene(BOX))
    assert not verdict.valid and "friction cone" in verdict.reason
    # at 10 degrees the 2 cm pads touch the faces with their ends: the contact line runs
    # atan(2 * 0.01 / 0.05) = 22 degrees off the normal, inside the cone
    small = _check(
        _pinch(degrees=10, opening=0.05 * np.cos(np.radians(10)) + 0.02 * np.sin(np.radians(10))), _scene(BOX)
    )
    assert small.valid


def test_fingers_that_would_reach_into_the_table_fail():
    deep = _pinch(position=(0, 0, 0.995))  # fingertip centre 5 mm above the table: it ends 5 mm below
    verdict = _check(deep, _scene(BOX))
    assert not verdict.valid and "table" in verdict.reason


def test_a_neighbour_beside_the_box_blocks_the_finger():
    neighbour = _label("next", (0.03, 0.08, 0.1), (0.05, 0, 0.95))  # 1 cm gap on the +x side
    verdict = _check(_pinch(), _scene(BOX, neighbour))
    assert not verdict.valid and "next" in verdict.reason


def test_suction_on_the_top_centre_seals_and_off_the_edge_does_not():
    assert _check(_cup((0, 0, 0.9)), _scene(BOX)).valid
    edge = _check(_cup((0.02, 0, 0.9)), _scene(BOX))  # a 1 cm cup rim reaches 5 mm beyond the 2.5 cm edge
    assert not edge.valid and "rim" in edge.reason
    table = _check(_cup((0.15, 0, 1.0)), _scene(BOX))
    assert not table.valid and "table" in table.reason
    hovering = _check(_cup((0, 0, 0.88)), _scene(BOX))  # 2 cm above the surface
    assert not hovering.valid and "off the surface" in hovering.reason


def test_double_suction_needs_both_cups_and_double_object_two_objects():
    both = _cup((0, 0, 0.9), "double_suction", [(0, -0.02, 0.9), (0, 0.02, 0.9)])
    assert _check(both, _scene(BOX)).valid
    one_off = _cup((0, 0, 0.9), "double_suction", [(0, -0.02, 0.9), (0, 0.07, 0.9)])
    assert not _check(one_off, _scene(BOX)).valid
    other = _label("other", (0.05, 0.08, 0.06), (0.06, 0, 0.97))
    pair = _cup((0.03, 0, 0.92), "double_object_suction", [(0, 0, 0.9), (0.06, 0, 0.94)])
    verdict = _check(pair, _scene(BOX, other))
    assert verdict.valid and sorted(verdict.target.split("+")) == ["box", "other"]
    same = _cup((0, 0, 0.9), "double_object_suction", [(0, -0.02, 0.9), (0, 0.02, 0.9)])
    assert not _check(same, _scene(BOX, other)).valid


def test_magnet_needs_metal():
    magnet = Grasp("box", "magnetic", np.array([0, 0, 0.9]), _yaw(0), 1.0)
    assert not _check(magnet, _scene(BOX)).valid
    metal = _label("box", (0.05, 0.08, 0.1), (0, 0, 0.95), metallic=True)
    assert _check(magnet, _scene(metal)).valid


def test_an_object_resting_on_the_target_makes_it_not_free():
    on_top = _label("lid", (0.04, 0.04, 0.02), (0, 0, 0.89))  # lying on the box's top face
    verdict = _check(_pinch(), _scene(BOX, on_top))
    assert not verdict.valid and "not free" in verdict.reason
    beside = _label("beside", (0.04, 0.04, 0.02), (0.2, 0, 0.99))  # on the table, far away
    assert _check(_pinch(), _scene(BOX, beside)).valid


@pytest.mark.parametrize("gripper", ["panda", "hcg"])
def test_opening_beyond_the_clearance_is_invalid(gripper):
    spec = load_gripper(gripper)
    verdict = _check(_pinch(opening=spec.max_opening_m + 0.01), _scene(BOX), spec)
    assert not verdict.valid


def test_hand_grasps_need_a_free_pose_and_antipodal_jaws():
    from graspctl.pipeline.spheres.hand_model import hand_model

    panda = load_gripper("panda")
    model = hand_model("panda")
    rotation = np.array([[0.0, -1, 0], [1, 0, 0], [0, 0, 1]])  # jaws close along camera x, approach +z
    target = np.array([0.0, 0.0, 0.92])  # the pads' centre, 2 cm below the box's top
    position = target - rotation @ model.workspace_centroid
    grasp = Grasp("box", "hand", position, rotation, 1.0, pose_frame="panda_hand")
    verdict = _check(grasp, _scene(BOX), panda)
    assert verdict.valid and verdict.target == "box", verdict.reason
    sunk = Grasp("box", "hand", position + np.array([0, 0, 0.05]), rotation, 1.0, pose_frame="panda_hand")
    verdict = _check(sunk, _scene(BOX), panda)
    assert not verdict.valid and "of box inside the open gripper" in verdict.reason  # the palm in the box
    turned = Grasp("box", "hand", target - np.eye(3) @ model.workspace_centroid, np.eye(3), 1.0)
    wide = _label("box", (0.05, 0.09, 0.1), (0, 0, 0.95))  # 9 cm across the jaws' 8 cm opening
    verdict = _check(turned, _scene(wide), panda)
    assert not verdict.valid and "inside the open gripper" in verdict.reason  # the jaws land on the box


def test_narrowest_width_is_the_smaller_side_seen_from_above_at_any_yaw():
    cuboid = Cuboid.from_pose_extents(_yaw(30.0), np.array([0, 0, 0.95]), np.array([0.09, 0.04, 0.1]))
    turned = ObjectLabel("box", "box", make_transform(cuboid.axes, cuboid.centroid), cuboid=cuboid)
    assert _scene(turned).narrowest_width("box") == pytest.approx(0.04, abs=1e-4)
    lying = _label("flat", (0.1, 0.15, 0.03), (0, 0, 0.985))  # 3 cm tall, but 10 cm across at its narrowest
    assert _scene(lying).narrowest_width("flat") == pytest.approx(0.1, abs=1e-4)


def test_grasping_volume_is_the_opening_for_jaws_and_the_thumb_reach_for_a_hand():
    from graspctl.pipeline.spheres.hand_model import hand_model
    from graspctl.reports.grasp_metrics import grasp_span_m

    assert grasp_span_m(load_gripper("panda")) == 0.08
    allegro = hand_model("allegro")
    span = grasp_span_m(load_gripper("allegro"))
    centroids = allegro.finger_centroids
    assert span > np.linalg.norm(centroids[1:] - centroids[0], axis=1).max()  # beyond the centroids
    assert span < 0.4  # and within the hand's size
    assert grasp_span_m(load_gripper("schmalz")) is None  # a suction tool closes around nothing
