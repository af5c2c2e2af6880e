# Hard scenario: a long occlusion. Target "tunnel" drives 6 km inside a low ridge (0.4 km
# high, so the UAVs may overfly it): no line of sight for about 200 s (t ~ 130-330 s), and it
# turns while hidden. The other target stays in the open. r0 35 km. Ours, for issue 13.

name: hard-occlusion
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
    - {name: uav1, sysid: 1, position_km: [0.0, 6.0, 0.5]}
    - {name: uav2, sysid: 2, position_km: [0.1, 8.0, 0.75]}
    - {name: uav3, sysid: 3, position_km: [0.2, 18.0, 1.0]}
    - {name: uav4, sysid: 4, position_km: [0.1, 16.0, 1.25]}

targets:
  - {name: open, initial_position_km: [3.0, 17.0]}
  - {name: tunnel, initial_position_km: [0.0, 4.0]}
truth:
  - name: open
    waypoints_km: [[3.0, 17.0], [10.0, 20.0], [16.0, 26.0], [24.0, 25.0]]
    speed_profile: [[0, 72], [200, 108], [700, 108]]
  - name: tunnel
    waypoints_km: [[0.0, 4.0], [4.0, 4.0], [9.0, 5.0], [10.5, 8.0], [16.0, 9.0]]
    speed_profile: [[0, 108], [700, 108]]
hard_threats:
  - {name: ridge, center_km: [7.2, 4.9, 0.0], semi_axes_km: [3.1, 0.5, 0.4], yaw_deg: 11}
  - {name: ridge-2, center_km: [9.9, 6.6, 0.0], semi_axes_km: [1.6, 0.5, 0.4], yaw_deg: 63}
  - {name: hill-west, center_km: [6.5, 18.5, 0.0], semi_axes_km: [0.9, 0.7, 1.5], yaw_deg: 23}
soft_threats:
  - {name: sam-1, center_km: [12.1, 23.9], sigma_km: [1.5, 1.2], rotation_deg: 45, intensity: 1.3}
  - {name: sam-4, center_km: [9.1, 1.3], sigma_km: [1.2, 1.6], rotation_deg: 30, intensity: 1.3}
