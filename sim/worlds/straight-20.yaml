name: straight-20
description: Straight 20 m channel, 1.2 m wide, 1.5 m deep, brackets on both walls, light sand roughness (paper Table 2).
seed: 20
trench:
  width: 1.2
  depth: 1.5
  sections:
    - {type: straight, length: 20}
floor:
  roughness: {amplitude: 0.004, correlation: 0.3}
brackets:
  spacing: 1.0
  start: 0.5
  heights: [0.3, 0.6, 0.9, 1.2]
  depth: 0.2
start: [1.0, 0.0, 0.0]
