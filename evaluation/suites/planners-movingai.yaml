suite: planners-movingai
description: >
  Every grid planner on every MovingAI scenario file in the shared data (a seeded sample of queries
  per file and seed): share of octile-optimal lengths (relative error <= 1e-5, no corner cutting),
  illegal paths, corner cuts, length / optimal and the median time per query.
  `trenchbot eval movingai` is a shortcut for this suite (A* and Dijkstra on every query by default).
task: trenchbot.evaluation.adapters.planners:run_movingai_file
revision: 1  # 1: the counts found / optimal_matches and length_ratio_max among the metrics
params:
  sample: 20
axes:
  planner:
    values: [astar, dijkstra, forward-astar, improved-astar, rrt]
    plugin: planner
  scen:
    kind: file
    label: scenario
    values:
      8room_000: {scen: "data:movingai/scen/8room_000.map.scen", map: "data:movingai/maps/8room_000.map"}
      arena: {scen: "data:movingai/scen/arena.map.scen", map: "data:movingai/maps/arena.map"}
      den312d: {scen: "data:movingai/scen/den312d.map.scen", map: "data:movingai/maps/den312d.map"}
      empty-32-32-even-1: {scen: "data:movingai/scen/empty-32-32-even-1.scen", map: "data:movingai/maps/empty-32-32.map"}
      empty-32-32-random-1: {scen: "data:movingai/scen/empty-32-32-random-1.scen", map: "data:movingai/maps/empty-32-32.map"}
      maze-128-128-1-even-1: {scen: "data:movingai/scen/maze-128-128-1-even-1.scen", map: "data:movingai/maps/maze-128-128-1.map"}
      maze-128-128-1-random-1: {scen: "data:movingai/scen/maze-128-128-1-random-1.scen", map: "data:movingai/maps/maze-128-128-1.map"}
      maze-32-32-2-even-1: {scen: "data:movingai/scen/maze-32-32-2-even-1.scen", map: "data:movingai/maps/maze-32-32-2.map"}
      maze-32-32-2-random-1: {scen: "data:movingai/scen/maze-32-32-2-random-1.scen", map: "data:movingai/maps/maze-32-32-2.map"}
      maze-32-32-4-even-1: {scen: "data:movingai/scen/maze-32-32-4-even-1.scen", map: "data:movingai/maps/maze-32-32-4.map"}
      maze-32-32-4-random-1: {scen: "data:movingai/scen/maze-32-32-4-random-1.scen", map: "data:movingai/maps/maze-32-32-4.map"}
      maze512-1-0: {scen: "data:movingai/scen/maze512-1-0.map.scen", map: "data:movingai/maps/maze512-1-0.map"}
      random-32-32-10-even-1: {scen: "data:movingai/scen/random-32-32-10-even-1.scen", map: "data:movingai/maps/random-32-32-10.map"}
      random-32-32-10-random-1: {scen: "data:movingai/scen/random-32-32-10-random-1.scen", map: "data:movingai/maps/random-32-32-10.map"}
      random-32-32-20-even-1: {scen: "data:movingai/scen/random-32-32-20-even-1.scen", map: "data:movingai/maps/random-32-32-20.map"}
      random-32-32-20-random-1: {scen: "data:movingai/scen/random-32-32-20-random-1.scen", map: "data:movingai/maps/random-32-32-20.map"}
      random-64-64-10-even-1: {scen: "data:movingai/scen/random-64-64-10-even-1.scen", map: "data:movingai/maps/random-64-64-10.map"}
      random-64-64-10-random-1: {scen: "data:movingai/scen/random-64-64-10-random-1.scen", map: "data:movingai/maps/random-64-64-10.map"}
      random512-10-0: {scen: "data:movingai/scen/random512-10-0.map.scen", map: "data:movingai/maps/random512-10-0.map"}
      room-32-32-4-even-1: {scen: "data:movingai/scen/room-32-32-4-even-1.scen", map: "data:movingai/maps/room-32-32-4.map"}
      room-32-32-4-random-1: {scen: "data:movingai/scen/room-32-32-4-random-1.scen", map: "data:movingai/maps/room-32-32-4.map"}
      room-64-64-8-even-1: {scen: "data:movingai/scen/room-64-64-8-even-1.scen", map: "data:movingai/maps/room-64-64-8.map"}
      room-64-64-8-random-1: {scen: "data:movingai/scen/room-64-64-8-random-1.scen", map: "data:movingai/maps/room-64-64-8.map"}
seeds: {count: 3}
metrics:
  - {name: optimal_fraction, label: optimal lengths, better: higher}
  - {name: length_ratio_mean, label: length / optimal, better: lower}
  - {name: median_ms, label: median time per query, unit: ms, better: lower}
  - {name: illegal, label: illegal paths, better: lower}
  - {name: corner_cuts, label: corner cuts, better: lower}
  - {name: found_fraction, label: queries solved, better: higher}
report: {method: planner, rows: [scen]}
