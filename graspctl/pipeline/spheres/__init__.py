"""The gripper-workspace-spheres planner (paper 002): special ellipsoids, orientation grids, metrics."""
