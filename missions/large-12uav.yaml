# large-12uav: a scale-up of the paper's scenario (not in the paper): 12 UAVs, 5 targets,
# 12 hard threats (hills) and 10 soft threats (air defences) over about 65 x 55 km, K = 2 followers
# per target (10 of 12 UAVs allocated; 2 spare). Each UAV holds its own altitude, 0.5..2.2 km.
# Every target path turns several times and drives through 2-3 hills (line of sight is lost);
# air defences sit 1.3-1.7 km off the paths. Motion limits as in paper-4uav.yaml.
# Frame: local ENU about `origin`, km; x = east, y = north, z = up.
# heading_deg is the paper's psi: counter-clockwise from EAST (0 = east, 90 = north), not compass.

name: large-12uav
origin: {lat_deg: 47.397742, lon_deg: 8.545594, alt_m: 488.0}   # PX4 SITL default location

timing: {dt_s: 3.0, duration_s: 1300.0}

algorithm:                       # unlisted parameters keep the paper's defaults
  alpha: 0.9
  coverage_k: 2
  standoff_km: 0.5

fleet:
  defaults:
    heading_deg: 0.0             # psi, CCW from east
    speed_kmh: 108.0
    speed: {min_kmh: 72.0, max_kmh: 180.0}
    accel: {min_mps2: -3.0, max_mps2: 3.0}
    turn_rate: {min_degps: -20.0, max_degps: 20.0}
    climb_rate_max_mps: 5.0
    altitude_gain_per_s: 0.5
    heading_tau_s: 0.5
    speed_tau_s: 0.01
    sensor: {sigma_az_deg: 1.0, sigma_el_deg: 1.0, r0_km: 70.0}
  uavs:
    - {name: uav01, sysid: 1, position_km: [0.0, 44.0, 0.5]}
    - {name: uav02, sysid: 2, position_km: [0.0, 40.0, 0.65]}
    - {name: uav03, sysid: 3, position_km: [0.0, 34.0, 0.8]}
    - {name: uav04, sysid: 4, position_km: [0.0, 30.0, 0.95]}
    - {name: uav05, sysid: 5, position_km: [0.0, 26.0, 1.1]}
    - {name: uav06, sysid: 6, position_km: [0.0, 22.0, 1.25]}
    - {name: uav07, sysid: 7, position_km: [0.0, 18.0, 1.4]}
    - {name: uav08, sysid: 8, position_km: [0.0, 14.0, 1.55]}
    - {name: uav09, sysid: 9, position_km: [0.0, 10.0, 1.7]}
    - {name: uav10, sysid: 10, position_km: [0.0, 6.0, 1.85]}
    - {name: uav11, sysid: 11, position_km: [0.0, 2.0, 2.0]}
    # uav12: a per-UAV override of fleet.defaults (noisier sensor, faster; r0_km etc. inherited)
    - {name: uav12, sysid: 12, position_km: [0.0, 48.0, 2.2],
       sensor: {sigma_az_deg: 2.0, sigma_el_deg: 2.0}, speed: {max_kmh: 200.0}}

targets:
  - {name: target-a, initial_position_km: [4.0, 42.0]}
  - {name: target-b, initial_position_km: [3.0, 31.0]}
  - {name: target-c, initial_position_km: [4.0, 24.0]}
  - {name: target-d, initial_position_km: [2.0, 16.0]}
  - {name: target-e, initial_position_km: [4.0, 6.0]}

truth:                           # emulator only; the ground station never reads this
  - name: target-a
    waypoints_km: [[4, 42], [14, 46], [24, 42], [34, 46], [44, 42], [52, 36], [46, 30], [40, 36]]
    speed_profile: [[0, 0], [200, 144], [400, 144], [800, 72], [1000, 144], [1300, 144]]
  - name: target-b
    waypoints_km: [[3, 31], [12, 34], [20, 29], [28, 33], [36, 28], [44, 31], [50, 26], [56, 30]]
    speed_profile: [[0, 54], [300, 108], [600, 108], [800, 0], [950, 0], [1050, 126], [1300, 126]]
  - name: target-c
    waypoints_km: [[4, 24], [13, 22], [21, 25], [30, 22], [38, 24], [46, 19], [54, 22], [58, 28]]
    speed_profile: [[0, 72], [400, 126], [700, 126], [900, 90], [1300, 90]]
  - name: target-d
    waypoints_km: [[2, 16], [10, 13], [18, 18], [26, 14], [34, 17], [40, 12], [48, 15], [55, 11]]
    speed_profile: [[0, 36], [300, 108], [500, 108], [700, 0], [900, 0], [1000, 144], [1300, 144]]
  - name: target-e
    waypoints_km: [[4, 6], [12, 2], [20, 7], [30, 3], [38, 8], [48, 4], [56, 9], [52, 16]]
    speed_profile: [[0, 90], [500, 126], [800, 54], [1000, 126], [1300, 126]]

hard_threats:                    # hills: a, b horizontal (a along yaw), c = height, km
  - {name: hill-01, center_km: [19.00, 44.00, 0.0], semi_axes_km: [1.0, 0.8, 1.6], yaw_deg: 58}
  - {name: hill-02, center_km: [39.00, 44.00, 0.0], semi_axes_km: [1.2, 0.9, 2.0], yaw_deg: -22}
  - {name: hill-03, center_km: [15.60, 31.75, 0.0], semi_axes_km: [0.9, 0.7, 1.2], yaw_deg: 58}
  - {name: hill-04, center_km: [25.60, 31.80, 0.0], semi_axes_km: [1.4, 0.8, 1.8], yaw_deg: 97}
  - {name: hill-05, center_km: [9.40, 22.80, 0.0], semi_axes_km: [1.0, 0.8, 0.9], yaw_deg: 77}
  - {name: hill-06, center_km: [25.50, 23.50, 0.0], semi_axes_km: [1.2, 1.0, 1.5], yaw_deg: 42}
  - {name: hill-07, center_km: [36.40, 23.60, 0.0], semi_axes_km: [0.8, 0.8, 2.0], yaw_deg: 14}
  - {name: hill-08, center_km: [14.00, 15.50, 0.0], semi_axes_km: [1.0, 0.7, 1.4], yaw_deg: 122}
  - {name: hill-09, center_km: [29.20, 15.20, 0.0], semi_axes_km: [1.3, 0.9, 1.0], yaw_deg: 96}
  - {name: hill-10, center_km: [8.00, 4.00, 0.0], semi_axes_km: [0.9, 0.8, 1.3], yaw_deg: 63}
  - {name: hill-11, center_km: [26.00, 4.60, 0.0], semi_axes_km: [1.5, 0.9, 1.7], yaw_deg: 58}
  - {name: hill-12, center_km: [35.60, 6.50, 0.0], semi_axes_km: [1.0, 0.7, 0.7], yaw_deg: 122}

soft_threats:                    # air defences
  - {name: sam-01, center_km: [10.46, 43.24], sigma_km: [1.5, 1.5], intensity: 1.4}
  - {name: sam-02, center_km: [29.48, 42.79], sigma_km: [1.4, 1.4], intensity: 1.4}
  - {name: sam-03, center_km: [7.10, 33.69], sigma_km: [1.3, 1.3], intensity: 1.3}
  - {name: sam-04, center_km: [21.82, 31.36], sigma_km: [1.6, 1.6], intensity: 1.5}
  - {name: sam-05, center_km: [17.44, 22.33], sigma_km: [1.5, 1.5], intensity: 1.4}
  - {name: sam-06, center_km: [32.88, 24.06], sigma_km: [1.4, 1.4], intensity: 1.4}
  - {name: sam-07, center_km: [4.74, 13.58], sigma_km: [1.3, 1.3], intensity: 1.3}
  - {name: sam-08, center_km: [22.58, 17.16], sigma_km: [1.5, 1.5], intensity: 1.5}
  - {name: sam-09, center_km: [15.34, 5.56], sigma_km: [1.5, 1.5], intensity: 1.4}
  - {name: sam-10, center_km: [33.09, 3.40], sigma_km: [1.2, 1.2], intensity: 1.3}

