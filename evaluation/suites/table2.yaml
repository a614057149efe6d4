suite: table2
description: >
  The paper's Table 2 on the simulated bench: the traditional and the proposed fusion of global
  and local planning in straight channels of 10, 20 and 30 m, five start/goal pairs each, five
  repeats (seeds) each. Time to goal and distance travelled per trial; also success, tracking
  error, local planner calls and replans. Time and length count trials that reached the goal;
  elapsed time and distance travelled count every trial. The paper's numbers are from the real trench.
task: trenchbot.evaluation.adapters.closed_loop:run_channel_trial
profile: profiles/table2-bench.yaml
axes:
  fusion:
    values: [traditional, proposed]
    plugin: fusion
    target: profile.fusion.type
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
  - {name: local_planner_calls, label: local planner calls, better: lower}
  - {name: replans, label: replans, better: lower}
report: {method: fusion, rows: [channel_m]}
paper:  # Jia et al. 2022, Table 2 (on site)
  - {where: {fusion: traditional, channel_m: 10}, values: {time_s: 79.4, path_length_m: 12.2}}
  - {where: {fusion: traditional, channel_m: 20}, values: {time_s: 164.3, path_length_m: 24.6}}
  - {where: {fusion: traditional, channel_m: 30}, values: {time_s: 240.7, path_length_m: 35.7}}
  - {where: {fusion: proposed, channel_m: 10}, values: {time_s: 61.2, path_length_m: 11.4}}
  - {where: {fusion: proposed, channel_m: 20}, values: {time_s: 131.6, path_length_m: 21.8}}
  - {where: {fusion: proposed, channel_m: 30}, values: {time_s: 197.8, path_length_m: 32.7}}
