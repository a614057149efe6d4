extends: robot
description: The robot profile with every device replaced by its byte-exact fake (ptys, fake I2C bus, synthetic depth) - the real drivers, no hardware.
devices:
  lidar: {type: rplidar-fake-pty, params: {mode: standard}}
  imu: {type: mpu6050-fake, params: {bus: 1, address: 0x68}}
  depth: {type: astra-depth, params: {backend: fake}}
  chassis: {type: chassis-fake-pty, params: {}}
  env: {type: env-fake-pty, params: {poll_hz: 1.0}}
mission:
  duration_s: 10
