"""Gripper specifications and kinematics."""

from graspctl.grippers.spec import CollisionPrimitive, GripperSpec

__all__ = ["CollisionPrimitive", "GripperSpec"]
