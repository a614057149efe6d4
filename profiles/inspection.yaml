extends: bench
description: >-
  Inspection mission on the bench trench: patrol with checkpoints every 5 m, alarms (hold on CH4,
  do not enter water), condition grades, the operator view served on localhost, report.html at the end.
devices:
  sim: {type: trench-sim, params: {world: straight-30}}
planner: {type: forward-astar}
controllers:
  tracker: {type: pid-tracker}
  dwa: {type: dwa}
fusion:
  type: inspection-mission
  params:
    start_chainage_m: 1.0        # the world's start
    length_m: 28.0               # chainage 1 -> 29
    checkpoint_every_m: 5.0
    checkpoint_sample_s: 3.0
    hold_timeout_s: 15.0
    on_hold_timeout: continue
    navigation_type: proposed
    navigation_params: {}
observers:
  monitor: {type: inspection-monitor}
  view: {type: operator-view, params: {serve: true}}
mission:
  duration_s: 400
