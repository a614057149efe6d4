extends: base
description: Smallest closed loop - loopback devices in an endless straight corridor, dead reckoning.
clock: simulated
devices:
  chassis: {type: loopback-chassis}
  lidar: {type: loopback-lidar, params: {chassis: chassis}}
  imu: {type: loopback-imu, params: {chassis: chassis}}
chassis: chassis
slam: {type: dead-reckoning}
mission:
  duration_s: 20
