"""Executing grasps in MuJoCo (grippers.simulation): the Panda's jaws on boxes whose outcome follows from
Coulomb friction worked out by hand, determinism, and the Allegro's tree as its URDF gives it."""

import numpy as np
import pytest

from graspctl.grippers.closing import closing_model
from graspctl.grippers.registry import load_gripper
from graspctl.grippers.simulation import ExecutionOptions, SimObject, execute, scene_xml

PAD_Z = 0.105  # along the Panda's approach, the middle of its finger pads
DOWN = np.column_stack([[-1.0, 0, 0], [0, 1.0, 0], [0, 0, -1.0]])  # approach down, jaws along world y


@pytest.fixture(scope="module")
def panda():
    return closing_model(load_gripper("panda"))


def cube(side: float, mass_kg: float, friction: float = 0.5) -> SimObject:
    corners = np.array(np.meshgrid(*[[-side / 2, side / 2]] * 3, indexing="ij")).reshape(3, -1).T
    pose = np.eye(4)
    pose[2, 3] = side / 2  # standing on the table
    return SimObject("box", corners, pose, mass_kg, friction)


def pinch(height_m: float) -> np.ndarray:
    """The Panda straight above the table, its pads' middle at this height."""
    pose = np.eye(4)
    pose[:3, :3] = DOWN
    pose[2, 3] = height_m + PAD_Z
    return pose


def test_a_pinch_across_a_small_box_lifts_it_and_one_above_it_lifts_nothing(panda):
    box = cube(0.05, 0.2)
    held = execute(panda, pinch(0.025), [box], "box")
    assert held.held and held.phase is None
    assert held.slip_m < 0.005
    assert held.target_lift_m == pytest.approx(ExecutionOptions().lift_m, abs=0.01)
    above = execute(panda, pinch(0.075), [box], "box")  # the pads 2.5 cm above the box's top
    assert not above.held and above.phase == "lift" and abs(above.target_lift_m) < 0.001


def test_friction_decides_how_heavy_a_box_the_jaws_lift(panda):
    """Two jaws pressing with the Franka Hand's 70 N, friction 0.5 (MuJoCo takes the larger of the two
    surfaces'): they hold up to 2 * 0.5 * 70 N = 70 N of weight, 7.1 kg. 5 kg stays, 10 kg slips out."""
    options = ExecutionOptions(finger_friction=0.5)
    assert load_gripper("panda").closing_effort == 70.0
    light = execute(panda, pinch(0.025), [cube(0.05, 5.0)], "box", options)
    assert light.held, light
    heavy = execute(panda, pinch(0.025), [cube(0.05, 10.0)], "box", options)
    assert not heavy.held and heavy.phase == "lift" and heavy.target_lift_m < 0.01


def test_the_same_grasp_executes_the_same_way_twice(panda):
    first = execute(panda, pinch(0.025), [cube(0.05, 0.2)], "box")
    second = execute(panda, pinch(0.025), [cube(0.05, 0.2)], "box")
    assert first == second


def test_the_allegro_is_built_on_its_urdf_tree():
    """Sixteen hinges with the URDF's ranges, one geom per collision body of the closing check, and a
    drive on each closing joint (flexion and the thumb's opposition; the spreads are not driven)."""
    import mujoco

    model = closing_model(load_gripper("allegro"))
    xml, closing = scene_xml(model, [cube(0.05, 0.2)], ExecutionOptions())
    sim = mujoco.MjModel.from_xml_string(xml)
    hinges = [sim.joint(j) for j in range(sim.njnt) if sim.jnt_type[j] == mujoco.mjtJoint.mjJNT_HINGE]
    assert len(hinges) == 16
    pin_model = model.kinematics.model
    for joint in hinges:
        index = pin_model.joints[pin_model.getJointId(joint.name)].idx_q
        assert joint.range == pytest.approx(
            [pin_model.lowerPositionLimit[index], pin_model.upperPositionLimit[index]]
        )
    gripper_geoms = sum(1 for g in range(sim.ngeom) if sim.geom_bodyid[g] not in (0, sim.body("box").id))
    assert gripper_geoms == len(model.bodies)
    assert set(closing) == {
        n for n in model.kinematics.joint_names if n not in ("joint_0.0", "joint_4.0", "joint_8.0")
    }
    assert sim.nu == len(closing) == 13
