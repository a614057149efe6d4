suite: table1
description: >
  The paper's Table 1: forward A* against improved A*, RRT and Dijkstra on the three trench scenes
  of trenchbot.plugins.planners.scenes (ground-truth grids of three simulated trench worlds with
  scenes: sim, or three drawn grids with scenes: grid; same size, start and goal). Per planner,
  scene and seed: median planning time over the timed repeats (after one warm-up), inflection
  points and collision risk of the planner's own path and of the same path after the shared
  smoothing step (high risk = corner cut, collision on the costmap, or clearance below the inscribed
  radius + one cell). Only RRT depends on the seed; the seeds of the deterministic planners repeat
  the timing. `trenchbot eval table1` is a shortcut for this suite.
task: trenchbot.evaluation.adapters.planners:run_table1_cell
revision: 1  # 1: smoothed-path metrics and the scenes parameter
params:
  repeats: 5
  smooth: false
  scene_seed: 0
  scenes: sim
axes:
  planner:
    values: [forward-astar, improved-astar, rrt, dijkstra]
    plugin: planner
  scene: [1, 2, 3]
seeds: {count: 10}
metrics:
  - {name: time_ms, label: planning time, unit: ms, better: lower}
  - {name: inflections, label: inflection points, better: lower}
  - {name: high_risk, label: high collision risk (share of runs), better: lower}
  - {name: inflections_smoothed, label: inflection points after the shared smoothing, better: lower}
  - {name: high_risk_smoothed, label: high collision risk after the shared smoothing (share of runs), better: lower}
  - {name: length_m, label: path length, unit: m, better: lower}
  - {name: corner_cuts, label: corner cuts, better: lower}
  - {name: min_clearance_m, label: minimum clearance, unit: m, better: higher}
  - {name: found, label: path found (share), better: higher}
report: {method: planner, rows: [scene]}
paper:  # Jia et al. 2022, Table 1; risk low = 0, high = 1
  - {where: {planner: forward-astar, scene: 1}, values: {time_ms: 11.78, inflections: 3, high_risk: 0}, source: "Jia et al. 2022, Table 1"}
  - {where: {planner: forward-astar, scene: 2}, values: {time_ms: 12.12, inflections: 3, high_risk: 0}, source: "Jia et al. 2022, Table 1"}
  - {where: {planner: forward-astar, scene: 3}, values: {time_ms: 12.45, inflections: 4, high_risk: 0}, source: "Jia et al. 2022, Table 1"}
  - {where: {planner: improved-astar, scene: 1}, values: {time_ms: 13.57, inflections: 5, high_risk: 1}, source: "Jia et al. 2022, Table 1"}
  - {where: {planner: improved-astar, scene: 2}, values: {time_ms: 13.56, inflections: 6, high_risk: 1}, source: "Jia et al. 2022, Table 1"}
  - {where: {planner: improved-astar, scene: 3}, values: {time_ms: 15.01, inflections: 5, high_risk: 1}, source: "Jia et al. 2022, Table 1"}
  - {where: {planner: rrt, scene: 1}, values: {time_ms: 6.28, inflections: 11, high_risk: 1}, source: "Jia et al. 2022, Table 1"}
  - {where: {planner: rrt, scene: 2}, values: {time_ms: 6.96, inflections: 9, high_risk: 1}, source: "Jia et al. 2022, Table 1"}
  - {where: {planner: rrt, scene: 3}, values: {time_ms: 8.45, inflections: 16, high_risk: 1}, source: "Jia et al. 2022, Table 1"}
  - {where: {planner: dijkstra, scene: 1}, values: {time_ms: 14.28, inflections: 7, high_risk: 1}, source: "Jia et al. 2022, Table 1"}
  - {where: {planner: dijkstra, scene: 2}, values: {time_ms: 14.75, inflections: 8, high_risk: 1}, source: "Jia et al. 2022, Table 1"}
  - {where: {planner: dijkstra, scene: 3}, values: {time_ms: 15.46, inflections: 6, high_risk: 1}, source: "Jia et al. 2022, Table 1"}
