"""The multimodal planner for hybrid grippers; see planner.py for the stages."""

from graspctl.pipeline.multimodal.planner import MultimodalOptions, MultimodalPlanner, gripper_modalities

__all__ = ["MultimodalOptions", "MultimodalPlanner", "gripper_modalities"]
