# Hybrid gripper modelled on the DLR Hybrid Compliant Gripper of the multimodal paper (our own URDF).
name: hcg
kind: hybrid
max_opening_m: 0.26
finger_width_m: 0.02
fingertip_size_m: [0.02, 0.02]
affordance_depth_m: 0.035
cup_diameters_m: [0.02, 0.02]
cup_force_n: 4.9
magnet: true
payload_kg: 1.5
urdf: hcg.urdf
base_frame: hcg_base
fingertip_frames: [left_tip, right_tip]
tip_frame_inset_m: 0.01
# closing a pinch: each finger swings in about its base joint (its other joints keep their planned values)
closed_joints: {left_base_flex: upper, right_base_flex: upper}
# assumed drive torques and holding forces for simulating grasps (the paper gives none): 3 N m at the
# base joint, about 20 N at the fingertips; a small 16 mm holding magnet's pull on steel
closing_effort: 3.0
magnet_force_n: 10.0
