# Hard scenario: weak sensors. The paper-4uav layout (first 700 s) with 2-degree sensors that
# detect a visible target with a constant probability 0.5 only, out to 15 km, plus one false
# detection per scan. Ours, for issue 13.

name: hard-weak
origin: {lat_deg: 47.397742, lon_deg: 8.545594, alt_m: 488.0}
timing: {dt_s: 3.0, duration_s: 700.0}
fleet:
  defaults:
    heading_deg: 0.0
    speed_kmh: 108.0
    speed: {min_kmh: 72.0, max_kmh: 180.0}
    accel: {min_mps2: -3.0, max_mps2: 3.0}
    turn_rate: {min_degps: -20.0, max_degps: 20.0}
    sensor: {sigma_az_deg: 2.0, sigma_el_deg: 2.0, r0_km: 70.0, p_detect: 0.5, max_range_km: 15.0, false_alarms_per_scan: 1.0}
  uavs:
    - {name: uav1, sysid: 1, position_km: [0.0, 6.0, 0.5]}
    - {name: uav2, sysid: 2, position_km: [0.1, 8.0, 0.75]}
    - {name: uav3, sysid: 3, position_km: [0.2, 18.0, 1.0]}
    - {name: uav4, sysid: 4, position_km: [0.1, 16.0, 1.25]}

targets:                         # what the ground station knows: rough start positions
  - {name: target1, initial_position_km: [3.0, 17.0]}
  - {name: target2, initial_position_km: [0.0, 4.0]}

truth:                           # emulator only; the ground station never reads this
  - name: target1                # ~42 km in 1300 s: a wide clockwise loop in the north
    waypoints_km: [[3.0, 17.0], [10.0, 20.0], [16.0, 26.0], [24.0, 25.0], [30.0, 20.0],
                   [27.0, 14.0], [20.0, 13.0], [14.0, 16.0]]
    speed_profile: [[0, 0], [200, 144], [400, 144], [800, 72], [1000, 144], [1300, 144]]
    altitude_m: 0.0
    loop: false
  - name: target2                # ~29 km: zig-zag east in the south, stops near (13.3, 5.8) km
    waypoints_km: [[0.0, 4.0], [7.0, 2.0], [13.0, 6.0], [18.0, 3.0], [24.0, 7.0], [28.0, 11.0],
                   [31.0, 16.0]]
    speed_profile: [[0, 36], [300, 108], [500, 108], [700, 0], [900, 0], [1000, 144], [1300, 144]]
    altitude_m: 0.0
    loop: false

hard_threats:                    # hills: a, b horizontal (a along yaw), c = height, km
  - {name: hill-west,   center_km: [6.5, 18.5, 0.0], semi_axes_km: [0.9, 0.7, 1.5], yaw_deg: 23}
  - {name: hill-north,  center_km: [20.0, 25.5, 0.0], semi_axes_km: [1.0, 0.8, 1.2], yaw_deg: -7}
  - {name: hill-east,   center_km: [28.5, 17.0, 0.0], semi_axes_km: [1.0, 1.5, 2.0], yaw_deg: 25}
  - {name: ridge-south, center_km: [23.0, 13.5, 0.0], semi_axes_km: [1.4, 0.7, 0.8], yaw_deg: 8}
  - {name: hill-start,  center_km: [4.0, 2.9, 0.0], semi_axes_km: [0.8, 0.8, 1.0]}
  - {name: hill-river,  center_km: [21.0, 5.0, 0.0], semi_axes_km: [1.5, 1.0, 1.6], yaw_deg: -56}
  - {name: massif,      center_km: [12.0, 12.0, 0.0], semi_axes_km: [2.0, 1.5, 2.0], yaw_deg: 45}

soft_threats:                    # air defences: G = intensity * exp(-d^T Q^-1 d / 2)
  - {name: sam-1, center_km: [12.1, 23.9], sigma_km: [1.5, 1.2], rotation_deg: 45, intensity: 1.3}
  - {name: sam-2, center_km: [27.9, 23.6], sigma_km: [1.5, 1.5], intensity: 1.4}
  - {name: sam-3, center_km: [25.0, 12.3], sigma_km: [1.8, 1.2], intensity: 1.2}
  - {name: sam-4, center_km: [9.1, 5.3], sigma_km: [1.2, 1.6], rotation_deg: 30, intensity: 1.3}
  - {name: sam-5, center_km: [13.6, 4.0], sigma_km: [1.5, 1.5], intensity: 1.5}
  - {name: sam-6, center_km: [22.0, 3.6], covariance_km2: [[1.96, 0.3], [0.3, 1.96]], intensity: 1.2}
  - {name: sam-7, center_km: [11.2, 19.0], sigma_km: [1.5, 1.5], intensity: 1.5}
