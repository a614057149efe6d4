extends: base
description: The paper's robot (section 3.2, 4) - RPLIDAR A2, MPU6050 at 200 Hz, Astra Pro depth, chassis controller, environmental board; wall clock.
clock: wall
devices:
  lidar:
    type: rplidar
    # frame: laser - scan-fusion moves the scans into base_link with the same robot.sensors.lidar mount
    params: {port: /dev/ttyUSB0, baudrate: 115200, mode: standard, reconnect_timeout_s: 10.0, frame: laser}
  imu:
    type: mpu6050
    params: {bus: 1, address: 0x68, rate_hz: 200.0, gyro_range_dps: 500, accel_range_g: 4, read_mode: fifo}
  depth:
    type: astra-depth
    params: {redist: null, width: 320, height: 240, fps: 30}
  chassis:
    type: chassis-serial
    params: {port: /dev/ttyACM0, baudrate: 115200, watchdog_ms: 300, command_timeout_s: 0.5}
  env:
    type: env-modbus
    params: {port: /dev/ttyUSB1, baudrate: 9600, slave: 1, poll_hz: 1.0}
chassis: chassis
perception:
  pseudo-laser: {type: pseudo-laser-paper}
  fusion: {type: scan-fusion}
  attitude: {type: attitude-complementary}
slam: {type: dead-reckoning}
mission:
  duration_s: 3600
