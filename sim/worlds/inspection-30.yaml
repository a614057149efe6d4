name: inspection-30
description: >-
  The bench's straight 30 m channel (straight-30) with the hazards an inspection mission must find:
  a hot cable joint at 8 m (left wall), a CH4 leak centred at 14 m and a 80 mm water pool from 21 to 24 m.
seed: 30
trench:
  width: 1.2
  depth: 1.5
  sections:
    - {type: straight, length: 30}
floor:
  roughness: {amplitude: 0.004, correlation: 0.3}
brackets:
  spacing: 1.0
  start: 0.5
  heights: [0.3, 0.6, 0.9, 1.2]
  depth: 0.2
water:
  - {start: 21.0, end: 24.0, depth: 0.08}
gas:
  sources:
    - {species: CH4, at: 14.0, peak: 15.0, spread: 1.5}
temperature:
  ambient_c: 18.0
  hot_spots:
    - {at: 8.0, side: left, height: 0.75, peak_c: 28.0, radius: 0.3}
start: [1.0, 0.0, 0.0]
