extends: base
description: The bench - simulated trench (until the simulator lands, the loopback corridor).
clock: simulated
devices:
  chassis: {type: loopback-chassis}
  lidar: {type: loopback-lidar, params: {chassis: chassis}}
  imu: {type: loopback-imu, params: {chassis: chassis}}
chassis: chassis
slam: {type: dead-reckoning}
mission:
  duration_s: 20
