extends: bench-devices
description: >-
  The bench (the README's main job) - an inspection mission in the simulated 30 m trench with a hot
  joint, a CH4 leak and a water pool: checkpoints every 5 m, alarms (hold on CH4, do not enter the
  water), per-segment grades, DIR/report.html, the operator recording in DIR/inspection/.
devices:
  sim: {type: trench-sim, params: {world: inspection-30}}
  depth: {type: fake-depth, params: {sim: sim, rate_hz: 2}}   # places IR hot spots (2 Hz, with the IR)
planner:
  type: forward-astar
  params: {unknown: free, cost_weight: 2.0, inscribed_radius: 0.2}  # as bench-nav: legs end in space the scan has not seen yet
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
    navigation_type: proposed    # each leg is the paper's fusion (forward A* + pid-tracker, DWA on obstacles)
slam: {type: adaptive, params: {loop_closure: false}}  # a straight trench has no loops: a false closure shortens the map
observers:
  monitor: {type: inspection-monitor}
  view: {type: operator-view, params: {serve: false}}
  recorder: {type: rerun-recorder, enabled: false}
mission:
  duration_s: 320
shortcuts:
  world: [devices.sim.params.world]
  fusion: [fusion.params.navigation_type]
  record: [observers.recorder.enabled]
