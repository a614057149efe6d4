suite: fig13
description: >
  Figure 13's parameter study of the adaptive keyframe SLAM on the simulated rough channel: the
  paper's (theta, tau, K) = (15 deg, 0.5 m, 20), (10 deg, 0.3 m, 20), (5 deg, 0.2 m, 10) and one
  setting below them ("lower thresholds made it worse again"), on the first 20 m of the rough-40
  world (roughness, pits, bumps, sand), against the ground truth: ATE, RPE
  per metre, map length error (negative = the paper's shortened map), keyframes and failures.
  The robot drives under the bench-nav profile (proposed fusion) towards a goal 19.5 m ahead.
task: trenchbot.evaluation.adapters.runtime:run_slam_sim
profile: bench-nav
profile_overrides:
  - devices.sim.params.world=rough-40
  - fusion.params.goal=[20.0, 0.0]
  - fusion.params.initial_pose=[0.5, 0.0, 0.0]
  - mission.duration_s=200
points:
  - {theta_deg: 15, tau_m: 0.5, k_failures: 20}
  - {theta_deg: 10, tau_m: 0.3, k_failures: 20}
  - {theta_deg: 5, tau_m: 0.2, k_failures: 10}
  - {theta_deg: 3, tau_m: 0.1, k_failures: 5}
targets:
  theta_deg: profile.slam.params.theta_deg
  tau_m: profile.slam.params.tau_m
  k_failures: profile.slam.params.k_failures
params: {}
axes:
  slam: {values: [adaptive], plugin: slam, target: profile.slam.type}
seeds: {count: 3}
metrics:
  - {name: ate_m, label: ATE, unit: m, better: lower}
  - {name: rpe_trans_m, label: RPE per metre, unit: m, better: lower}
  - {name: length_error, label: map length error, better: none}
  - {name: slam.keyframes, label: keyframes}
  - {name: slam.failures, label: registration failures, better: lower}
report: {method: [theta_deg, tau_m, k_failures]}
