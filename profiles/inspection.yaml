extends: bench
description: >-
  Inspection mission on the simulated trench with a hot joint, a CH4 leak and a water pool:
  checkpoints every 5 m, alarms (hold on CH4, do not enter water), per-segment grades, the
  operator view served on localhost, DIR/report.html at the end.
devices:
  sim: {type: trench-sim, params: {world: inspection-30}}
  depth: {type: fake-depth, params: {sim: sim, rate_hz: 2}}   # places IR hot spots (2 Hz, with the IR)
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
    # navigation_type: proposed  # delegate each leg to the paper's fusion (plugins/controllers); until the
    #                            # bench has a scan-matching SLAM the built-in wall-centring follower drives
observers:
  monitor: {type: inspection-monitor}
  view: {type: operator-view, params: {serve: true}}
mission:
  duration_s: 320
