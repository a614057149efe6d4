suite: fig13
description: >
  Figure 13's parameter study of the adaptive keyframe SLAM, as the SLAM area's
  `trenchbot eval fig13` runs it: the simulated rough 30 m trench recorded once (160 s, seed 0)
  and replayed into the adaptive plugin with the paper's (theta, tau, K) = (15 deg, 0.5 m, 20),
  (10 deg, 0.3 m, 20), (5 deg, 0.2 m, 10), the tilt test off, two settings below the paper's
  ("lower thresholds made it worse again"), and the fixed-keyframe and KISS-ICP baselines.
  Scored against the simulator's ground truth: ATE, map length error (negative = the paper's
  shortened map), RPE per metre, keyframes, registration failures. Replays are deterministic:
  one seed.
task: trenchbot.evaluation.adapters.slam:run_fig13_setting
params: {bag_duration_s: 160.0, bag_seed: 0}
points:
  - {setting: "15/0.5/20", slam: adaptive, theta_deg: 15.0, tau_m: 0.5, k_failures: 20}
  - {setting: "10/0.3/20", slam: adaptive, theta_deg: 10.0, tau_m: 0.3, k_failures: 20}
  - {setting: "5/0.2/10", slam: adaptive, theta_deg: 5.0, tau_m: 0.2, k_failures: 10}
  - {setting: "3/0.1/5", slam: adaptive, theta_deg: 3.0, tau_m: 0.1, k_failures: 5}
  - {setting: "2/0.1/5", slam: adaptive, theta_deg: 2.0, tau_m: 0.1, k_failures: 5}
  - {setting: "tilt test off", slam: adaptive, theta_deg: null, tau_m: 0.2, k_failures: 10}
  - {setting: fixed-keyframe, slam: fixed-keyframe}
  - {setting: kiss-icp, slam: kiss-icp}
seeds: [0]
metrics:
  - {name: ground_truth.ate_m, label: ATE, unit: m, better: lower}
  - {name: ground_truth.map_length_error, label: map length error, better: none}
  - {name: ground_truth.rpe_trans_m, label: RPE per metre, unit: m, better: lower}
  - {name: slam.keyframes, label: keyframes}
  - {name: slam.failures, label: registration failures, better: lower}
  - {name: wall_time_s, label: wall time for the replay, unit: s, better: lower}
report: {method: setting}
