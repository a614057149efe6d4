name: hanging-cable
description: Straight 10 m channel with a cable hanging across at 4 m, 0.25 m above the floor - between the LIDAR plane (0.16 m) and the robot's top (0.35 m) - and one along the left wall at 7 m. For the depth/pseudo-laser tests.
seed: 4
trench:
  width: 1.2
  depth: 1.5
  sections:
    - {type: straight, length: 10}
floor:
  roughness: {amplitude: 0.002, correlation: 0.3}
brackets:
  spacing: 1.0
  start: 0.5
  heights: [0.3, 0.6, 0.9, 1.2]
  depth: 0.2
hanging_cables:
  - {at: 4.0, height: 0.25, sag: 0.1, diameter: 0.03, direction: across}
  - {at: 7.0, height: 0.22, sag: 0.06, diameter: 0.04, direction: along, span: 1.2, offset: 0.4}
start: [1.0, 0.0, 0.0]
