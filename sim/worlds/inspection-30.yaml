name: inspection-30
description: >-
  The bench's straight 30 m channel (straight-30) with the hazards an inspection mission must find:
  a hot cable joint at 8 m (left wall), a CH4 leak centred at 14 m and a 80 mm water pool from 21 to 24 m;
  and a worker who walks in from the far end, stands in the robot's way at 18 m, then walks back.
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
# The bench mission meets this worker on its outbound leg, after checkpoint cp-16m (left at ~102 s).
# The worker waits in the far end's corner (the access shaft, beyond the flooded section the mission
# does not enter), walks down the middle of the trench at 0.37 m/s from 61.5 s, through the water, and
# stops at 18 m at 91.5 s, while the robot is still more than 3 m short of them; works there (the robot
# stops 0.3 m short, ~108 s, and waits), then at 112 s walks back to the corner at 0.4 m/s, faster than
# the robot, and stays there. Times are simulated seconds of the run. The robot meets the worker
# standing if it reaches 18 m up to ~17 s early or ~3 s late; later, it follows the worker out without
# stopping; a schedule more than ~17 s early would let the walking worker run into it.
dynamic_obstacles:
  - type: cylinder
    radius: 0.15
    height: 1.7
    motion: keyframes
    at: 29.3
    offset: 0.43
    keyframes:
      - {t: 0.0, at: 29.3, offset: 0.43}
      - {t: 60.0, at: 29.3, offset: 0.43}
      - {t: 61.5, at: 29.0, offset: 0.0}
      - {t: 91.5, at: 18.0, offset: 0.0}
      - {t: 112.0, at: 18.0, offset: 0.0}
      - {t: 139.5, at: 29.0, offset: 0.0}
      - {t: 141.0, at: 29.3, offset: 0.43}
start: [1.0, 0.0, 0.0]
