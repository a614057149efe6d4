extends: base
description: Replay a CARMEN log (FLASER / ROBOTLASER1 / ODOM) through the adaptive SLAM; used by `trenchbot slam`.
clock: simulated
robot:
  sensors:
    lidar: {x: 0.0, y: 0.0, z: 0.0}
devices:
  log: {type: replay-carmen, params: {path: ""}}
slam: {type: adaptive}
mission:
  duration_s: 1.0e9
  control_rate_hz: 10
  stop_when_finished: true
