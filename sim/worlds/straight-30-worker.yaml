name: straight-30-worker
description: >-
  straight-30 (the paper's Table 2 channel) with a worker who walks towards the robot, stands beside the path
  at 14.5 m while it passes, and later walks off to the start end: the bench-nav mission's dynamic obstacle.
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
# The worker walks towards the robot at 0.3 m/s from 17.5 m and stops at 14.5 m beside the path (offset
# 0.33 m: 0.18 m from the centre line, 3 cm from a centred robot's side, so the robot swerves round
# them; the proposed fusion sees an obstacle that was not on the map the global path was planned on). They stand there until 150 s (the
# robot passes them at ~70 s and reaches the goal at ~150 s), then walk to the start end at 0.4 m/s,
# behind the robot, and wait in its corner (the access shaft). Times are simulated seconds of the run.
dynamic_obstacles:
  - type: cylinder
    radius: 0.15
    height: 1.7
    motion: keyframes
    at: 17.5
    offset: 0.33
    keyframes:
      - {t: 0.0, at: 17.5, offset: 0.33}
      - {t: 10.0, at: 14.5, offset: 0.33}
      - {t: 150.0, at: 14.5, offset: 0.33}
      - {t: 185.0, at: 0.5, offset: 0.33}
      - {t: 186.0, at: 0.35, offset: 0.43}
start: [1.0, 0.0, 0.0]
