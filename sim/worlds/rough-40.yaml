name: rough-40
description: 'Rough 40 m trench for SLAM: 2 cm floor roughness, half of it sand (slip),
  3 pits or bumps per 10 m, two ramps of 6-18 deg, one bend. Generated: trenchbot
  world generate --seed 2022 --length 40 --bends 1 --roughness 0.02 --sand 0.5 --pits
  3 --slopes 2 --obstacles 0.5 --hanging 0.5 --name rough-40'
seed: 2022
trench:
  width: 1.2
  depth: 1.5
  sections:
  - type: straight
    length: 22.19
  - type: bend
    angle_deg: 59.9
    radius: 2.3
  - type: straight
    length: 15.40545988952741
  junctions: []
  end_walls: true
floor:
  roughness:
    amplitude: 0.02
    correlation: 0.3
  slopes:
  - at: 22.43
    length: 2.42
    angle_deg: 12.8
    channel: 0
  - at: 25.89
    length: 2.42
    angle_deg: -12.8
    channel: 0
  - at: 9.08
    length: 2.35
    angle_deg: 7.6
    channel: 0
  - at: 14.23
    length: 2.35
    angle_deg: -7.6
    channel: 0
  steps: []
  pits:
  - at: 35.12
    offset: -0.16
    radius: 0.34
    depth: 0.064
    channel: 0
  - at: 23.54
    offset: -0.17
    radius: 0.33
    depth: 0.053
    channel: 0
  - at: 21.13
    offset: 0.33
    radius: 0.24
    depth: 0.053
    channel: 0
  - at: 28.96
    offset: -0.24
    radius: 0.3
    depth: 0.055
    channel: 0
  - at: 7.74
    offset: -0.2
    radius: 0.29
    depth: 0.029
    channel: 0
  - at: 4.33
    offset: 0.2
    radius: 0.29
    depth: 0.053
    channel: 0
  - at: 12.38
    offset: -0.15
    radius: 0.18
    depth: 0.037
    channel: 0
  - at: 4.03
    offset: 0.21
    radius: 0.27
    depth: 0.03
    channel: 0
  - at: 35.23
    offset: -0.21
    radius: 0.26
    depth: 0.062
    channel: 0
  - at: 10.61
    offset: 0.34
    radius: 0.17
    depth: 0.042
    channel: 0
  bumps:
  - at: 21.94
    offset: 0.12
    radius: 0.19
    height: 0.033
    channel: 0
  - at: 12.42
    offset: -0.06
    radius: 0.39
    height: 0.028
    channel: 0
  - at: 28.68
    offset: 0.22
    radius: 0.29
    height: 0.053
    channel: 0
  sand:
  - start: 16.58
    end: 26.58
    slip: 0.128
    roughness: 0.0099
    channel: 0
  - start: 9.06
    end: 19.06
    slip: 0.103
    roughness: 0.0066
    channel: 0
brackets:
  enabled: true
  spacing: 1.25
  start: 0.5
  heights:
  - 0.3
  - 0.6
  - 0.9
  - 1.2
  depth: 0.2
  thickness: 0.04
  sides: both
  cables_per_arm: 2
  cable_diameter: 0.05
  channels:
  - 0
hanging_cables:
- at: 21.02
  height: 0.596
  sag: 0.156
  diameter: 0.04
  direction: across
  span: 1.0
  offset: 0.0
  channel: 0
obstacles:
- at: 32.82
  offset: 0.0
  yaw_deg: 90.0
  channel: 0
  type: pipe
  diameter: 0.064
  length: 1.16
  elevation: 0.0
dynamic_obstacles: []
water:
- start: 29.3
  end: 30.38
  depth: 0.023
  channel: 0
gas:
  background:
    CH4: 0.0
    CO: 0.0
    H2S: 0.0
    O2: 20.9
  sources:
  - species: H2S
    at: 7.91
    peak: 3.1
    spread: 2.09
    channel: 0
  - species: O2
    at: 11.04
    peak: -2.44
    spread: 2.63
    channel: 0
temperature:
  ambient_c: 18.7
  gradient_c_per_m: 0.0
  hot_spots:
  - at: 13.55
    side: left
    height: 0.35
    peak_c: 27.5
    radius: 0.3
    channel: 0
humidity:
  ambient_percent: 70.0
  near_water_percent: 95.0
  water_reach: 3.0
start:
- 1.0
- 0.0
- 0.0
