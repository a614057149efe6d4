extends: bench
description: >
  The navigation bench of the Table 2 suite: the simulated channel with the paper's sensors,
  forward A* on the prior map, the PID path tracker, DWA as the local planner, and a fusion
  policy (the suite's axis sets its type; the task sets world, start, goal and prior map).
devices:
  sim: {type: trench-sim, params: {world: straight-10}}
planner: {type: forward-astar}
controllers:
  tracker: {type: pid-tracker}
  dwa: {type: dwa}
fusion: {type: proposed}
mission: {duration_s: 250}
