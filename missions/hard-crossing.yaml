# Hard scenario: two targets cross within 100 m of each other at the same time (t ~ 333 s),
# one heading east, one north, both at 108 km/h; then they part. Identity must survive the
# crossing (identity_swaps 0). Ours, for issue 13; no threats in the crossing area.

name: hard-crossing
origin: {lat_deg: 47.397742, lon_deg: 8.545594, alt_m: 488.0}
timing: {dt_s: 3.0, duration_s: 700.0}
fleet:
  defaults:
    heading_deg: 0.0
    speed_kmh: 108.0
    speed: {min_kmh: 72.0, max_kmh: 180.0}
    accel: {min_mps2: -3.0, max_mps2: 3.0}
    turn_rate: {min_degps: -20.0, max_degps: 20.0}
    sensor: {sigma_az_deg: 1.0, sigma_el_deg: 1.0, r0_km: 35.0}
  uavs:
    - {name: uav1, sysid: 1, position_km: [-1.0, 9.0, 0.5]}
    - {name: uav2, sysid: 2, position_km: [-1.0, 11.0, 0.75]}
    - {name: uav3, sysid: 3, position_km: [9.0, -1.0, 1.0]}
    - {name: uav4, sysid: 4, position_km: [11.0, -1.0, 1.25]}

targets:
  - {name: east, initial_position_km: [0.5, 10.2]}
  - {name: north, initial_position_km: [10.2, 0.5]}
truth:
  - name: east
    waypoints_km: [[0.0, 10.0], [20.0, 10.05], [26.0, 14.0]]
    speed_profile: [[0, 108], [700, 108]]
  - name: north
    waypoints_km: [[10.0, 0.0], [10.0, 20.0], [6.0, 26.0]]
    speed_profile: [[0, 108], [700, 108]]
hard_threats:
  - {name: hill-a, center_km: [4.0, 16.0, 0.0], semi_axes_km: [0.8, 0.8, 1.5]}
  - {name: hill-b, center_km: [16.0, 4.0, 0.0], semi_axes_km: [0.8, 0.8, 1.5]}
soft_threats:
  - {name: sam-1, center_km: [15.0, 15.0], sigma_km: [1.5, 1.5], intensity: 1.2}
