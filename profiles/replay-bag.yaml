extends: base
description: Replay a ROS 1 / ROS 2 bag (laser, IMU, odometry topics) through the adaptive SLAM; used by `trenchbot slam`.
clock: simulated
devices:
  log: {type: replay-bag, params: {path: ""}}
slam: {type: adaptive}
mission:
  duration_s: 1.0e9
  control_rate_hz: 10
  stop_when_finished: true
