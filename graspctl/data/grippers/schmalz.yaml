# A single 30 mm bellows suction cup on a straight tool.
name: schmalz
kind: suction
cup_diameters_m: [0.03]
cup_force_n: 20.0
payload_kg: 1.5
collision:
  - {shape: box, size: [0.04, 0.04, 0.12], pose: [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, -0.06], [0, 0, 0, 1]]}
