# Allegro right hand (16 joints), from example-robot-data.
name: allegro
kind: hand
max_opening_m: 0.16
finger_width_m: 0.028
payload_kg: 1.0
urdf: example-robot-data:allegro_hand_description/urdf/allegro_right_hand.urdf
base_frame: palm_link
# thumb first: the opening is the thumb-index distance
fingertip_frames: [link_15.0_tip, link_3.0_tip, link_7.0_tip, link_11.0_tip]
# closing: every flexion joint to its upper limit, the thumb's opposition joint (12.0) too; the three
# fingers' spread joints (0.0, 4.0, 8.0) stay open
closed_joints:
  joint_1.0: upper
  joint_2.0: upper
  joint_3.0: upper
  joint_5.0: upper
  joint_6.0: upper
  joint_7.0: upper
  joint_9.0: upper
  joint_10.0: upper
  joint_11.0: upper
  joint_12.0: upper
  joint_13.0: upper
  joint_14.0: upper
  joint_15.0: upper
# the Allegro Hand v4's joint torque
closing_effort: 0.7
