# Franka Emika Panda parallel-jaw hand, from example-robot-data (the arm joints are locked).
name: panda
kind: parallel
max_opening_m: 0.08
finger_width_m: 0.02
fingertip_size_m: [0.02, 0.018]
affordance_depth_m: 0.04
payload_kg: 3.0
urdf: example-robot-data:panda_description/urdf/panda.urdf
base_frame: panda_hand
fingertip_frames: [panda_leftfinger, panda_rightfinger]
joints: [panda_finger_joint1, panda_finger_joint2]
# closing: both jaws to their lower limit (fingers together)
closed_joints: {panda_finger_joint1: lower, panda_finger_joint2: lower}
# the Franka Hand's continuous grasping force
closing_effort: 70.0
