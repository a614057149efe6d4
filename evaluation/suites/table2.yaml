suite: table2
description: >
  The paper's Table 2 on the simulated bench (the controllers area's experiment,
  trenchbot.plugins.controllers.table2, run case by case): the traditional and the proposed fusion
  of global and local planning in straight channels of 10, 20 and 30 m, five start/goal pairs with
  a seeded dynamic obstacle each, five repeats (seeds: sensor noise and slip) each. Time to goal and distance travelled per trial; also success, tracking
  error, local planner calls and replans. Time and length count trials that reached the goal;
  elapsed time and distance travelled count every trial. The paper's numbers are from the real trench.
task: trenchbot.evaluation.adapters.table2:run_table2_case
profile: bench-nav  # resolved by the harness so that its content enters the run ids
params:
  scene_seed: 0
  overrides: []
axes:
  fusion:
    values: [traditional, proposed]
    plugin: fusion
  channel_m: [10, 20, 30]
  pair: [0, 1, 2, 3, 4]
seeds: {count: 5}
metrics:
  - {name: time_s, label: time to goal, unit: s, better: lower}
  - {name: path_length_m, label: path length, unit: m, better: lower}
  - {name: success, label: goal reached (share), better: higher}
  - {name: elapsed_s, label: mission time (every trial), unit: s}
  - {name: travelled_m, label: distance travelled (every trial), unit: m}
  - {name: tracking_error_m, label: mean tracking error, unit: m, better: lower}
  - {name: collisions, label: collisions, better: lower}
  - {name: min_clearance_m, label: minimum clearance, unit: m, better: higher}
  - {name: path_excess_m, label: path excess over the start-to-stop chord, unit: m, better: lower}
  - {name: goal_error_m, label: true distance to the goal at the stop, unit: m, better: lower}
  - {name: local_planner_calls, label: local planner calls, better: lower}
  - {name: replans, label: replans, better: lower}
report: {method: fusion, rows: [channel_m]}
paper:  # Jia et al. 2022, Table 2 (on site)
  - {where: {fusion: traditional, channel_m: 10}, values: {time_s: 79.4, path_length_m: 12.2}, source: "Jia et al. 2022, Table 2 (on site)"}
  - {where: {fusion: traditional, channel_m: 20}, values: {time_s: 164.3, path_length_m: 24.6}, source: "Jia et al. 2022, Table 2 (on site)"}
  - {where: {fusion: traditional, channel_m: 30}, values: {time_s: 240.7, path_length_m: 35.7}, source: "Jia et al. 2022, Table 2 (on site)"}
  - {where: {fusion: proposed, channel_m: 10}, values: {time_s: 61.2, path_length_m: 11.4}, source: "Jia et al. 2022, Table 2 (on site)"}
  - {where: {fusion: proposed, channel_m: 20}, values: {time_s: 131.6, path_length_m: 21.8}, source: "Jia et al. 2022, Table 2 (on site)"}
  - {where: {fusion: proposed, channel_m: 30}, values: {time_s: 197.8, path_length_m: 32.7}, source: "Jia et al. 2022, Table 2 (on site)"}
