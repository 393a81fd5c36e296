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
