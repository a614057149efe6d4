extends: bench-devices
description: The bench with navigation - forward A* global path, proposed fusion (pid-tracker + DWA), from the world's start to 1.5 m before the far end, past a worker standing beside the path (straight-30-worker).
devices:
  sim: {type: trench-sim, params: {world: straight-30-worker}}
  env: {enabled: false}
  ir: {enabled: false}
perception:
  attitude: {type: attitude-complementary}
  pseudo-laser: {type: pseudo-laser-geometric}
  scan-fusion: {type: scan-fusion}
slam:
  type: adaptive
  params:
    loop_closure: false          # a straight trench has no loops: a false closure shortens the map
    scale_estimator: anchored-runs  # the slip over runs measured against one submap each (docs/slam.md)
    scale_min_samples: 2         # for scale_estimator=samples: only the end walls pin the axis, two samples by the start
planner:
  type: forward-astar
  params: {unknown: free, cost_weight: 2.0, inscribed_radius: 0.2}
controllers:
  tracker: {type: pid-tracker}
  dwa: {type: dwa}
fusion:
  type: proposed
  params:
    goal: [28.5, 0.0]
    initial_pose: [1.0, 0.0, 0.0]
    end_run: true                # the run ends 1 s (end_run_after_s) after the mission is over
observers:
  monitor: {type: nav-monitor}
  recorder: {type: rerun-recorder, enabled: false}
mission:
  duration_s: 240
shortcuts:
  world: [devices.sim.params.world]
  fusion: [fusion.type]
  record: [observers.recorder.enabled]
