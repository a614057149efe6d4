suite: slam-rough
description: >
  The SLAM plugins on the simulated rough 30 m trench (ramps of 8 and 12 deg, bumps, pits, brackets
  every metre), one bag per seed: each seed records its own 160 s run with `trenchbot sim record`
  (sensor noise, slip, the floor's roughness), so the comparison is a distribution over recordings,
  not one bag. Figure 13's bag is seed 0. Every plugin runs with its defaults. Scored against the
  simulator's ground truth: ATE, map length error (negative = shortened map), RPE per metre.
task: trenchbot.evaluation.adapters.slam:run_fig13_setting
params: {bag_duration_s: 160.0}
points:
  - {setting: adaptive, slam: adaptive}
  - {setting: fixed-keyframe, slam: fixed-keyframe}
  - {setting: kiss-icp, slam: kiss-icp}
  - {setting: dead-reckoning, slam: dead-reckoning}
seeds: [0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15, 16, 17, 18, 19, 20, 21, 22, 23, 24, 25, 26, 27, 28, 29]
metrics:
  - {name: ground_truth.ate_m, label: ATE, unit: m, better: lower}
  - {name: ground_truth.map_length_error, label: map length error, better: none}
  - {name: ground_truth.rpe_trans_m, label: RPE per metre, unit: m, better: lower}
  - {name: slam.keyframes, label: keyframes}
  - {name: wall_time_s, label: wall time for the replay, unit: s, better: lower}
report: {method: setting}
