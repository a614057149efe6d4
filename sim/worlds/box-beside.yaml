name: box-beside
description: Straight 10 m channel, 1.2 m wide, with a 0.30 m high box against the right wall at 4 m (0.4 m long, 0.6 m wide) that leaves 0.6 m free beside it for the 0.30 m wide robot; brackets only above the robot's top. For the path clearance tests (clearance_m, docs/navigation.md).
seed: 7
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
  heights: [0.6, 0.9, 1.2]
  depth: 0.2
obstacles:
  - {type: box, at: 4.0, offset: -0.3, size: [0.4, 0.6, 0.3]}
start: [1.0, 0.0, 0.0]
