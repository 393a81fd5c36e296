# Rectangular vacuum hand with four coplanar cups in a 2x2 grid (the multi-cup paper's gripper).
name: msc4
kind: multi_cup
cup_diameters_m: [0.02, 0.02, 0.02, 0.02]
cup_layout: [[-0.025, -0.025], [0.025, -0.025], [-0.025, 0.025], [0.025, 0.025]]
cup_force_n: 5.0
hand_outline_m: [0.08, 0.08]
payload_kg: 2.0
