extends: base
description: The simulated 30 m straight trench with fake LIDAR, depth camera, IMU, chassis, environment and IR sensors.
clock: simulated
devices:
  sim: {type: trench-sim, params: {world: straight-30}}
  chassis: {type: fake-chassis, params: {sim: sim}}
  lidar: {type: fake-lidar, params: {sim: sim}}
  depth: {type: fake-depth, params: {sim: sim, rate_hz: 10}}
  imu: {type: fake-imu, params: {sim: sim}}
  env: {type: fake-env, params: {sim: sim}}
  ir: {type: fake-ir, params: {sim: sim}}
chassis: chassis
perception:                      # the paper's chain: attitude, depth -> pseudo-laser (eqs. 1-8), fusion (eq. 9)
  attitude: {type: attitude-complementary}
  pseudo-laser: {type: pseudo-laser-paper}
  scan-fusion: {type: scan-fusion}
slam: {type: dead-reckoning}
mission:
  duration_s: 20
