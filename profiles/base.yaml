description: Shared defaults - the paper's robot geometry and sensor mounts; extended by the others.
seed: 0
robot:
  length: 0.50
  width: 0.30
  body_height: 0.12
  top_height: 0.35
  track_width: 0.25
  max_step: 0.09
  max_slope_deg: 35
  cruise_speed: 0.2
  cruise_turn_rate: 0.1
  sensors:
    lidar: {x: 0.0, y: 0.0, z: 0.16}
    depth: {x: 0.22, y: 0.0, z: 0.25}
    imu: {x: 0.0, y: 0.0, z: 0.06}
    ir: {x: 0.20, y: 0.0, z: 0.30}
    hd: {x: 0.20, y: 0.0, z: 0.30}
mission:
  duration_s: 60
  control_rate_hz: 10
logging:
  level: info
