# tagloc synthetic scene, format tagloc_scene/1 (full schema: docs/SIMULATION.md).
# Units: lengths metres, angles radians, times seconds, grey levels 0..255, reflectances 0..1.
# Frames: `scene` is this file's fixed frame (z up). A tag pose is T_scene_tag: position + rpy [roll, pitch, yaw]
# (R = Rz(yaw) Ry(pitch) Rx(roll)) or quaternion [x, y, z, w]; tag frame of docs/FRAMES.md (x right, y up as printed,
# z out of the face). The world frame `map` of the ground truth is the reference tag's frame.
#   name, seed, start_time (stamp of the first frame, s)
#   camera: width, height, fx, fy, cx, cy (pixels), distortion_model (plumb_bob | rational_polynomial | equidistant),
#           D, fps (full rate), exposure (shutter time, s; drives the motion blur)
#   camera_mount: [x, y, z, yaw, pitch, roll] of camera_optical_frame in base_link (as the launch's camera_mount arg)
#   family, tag_size (black border edge), reference_tag, tags: [{id, position, rpy | quaternion, size (optional),
#           illumination: {gain, offset (grey levels), gradient (gain change centre -> right edge)}}]
#   surfaces: background, each {type: box_inside {min, max} | cylinder_inside {centre [x, y], radius, min_z, max_z} |
#           rectangle {position, rpy, size [w, h]}, albedo, texture (smooth variation amplitude), gradient (albedo per
#           metre of height), clutter (count of posters/boxes/cables), mesh (net cell size, 0 = none), texel}
#   effects: noise_sigma (grey), blur_sigma (px), vignetting (corner loss 0..1), motion_blur, supersample (samples per
#           edge pixel), exposure_gain (grey of reflectance 1), ink, paper (tag reflectances),
#           water: {attenuation (1/m), backscatter (grey), turbidity (1/m), scatter_sigma (px)}
#   registration: pairs ([parent, child] or {parent, child, position, look_at}; default consecutive ids then the
#           last back to the first), dwell, transit (min s per move), transit_speed (m/s), jitter_translation (m),
#           jitter_rotation (rad), reach {min, max} (box of camera positions for the viewpoint search),
#           min_tag_pixels, image_margin (fraction of the image height kept free)
#   localisation: waypoints [{t, position, look_at}] (camera path, C1 spline), sway_roll, sway_pitch, sway_period
#   fixtures: registration_fps, localisation_fps (frame rates of the small test bags; --fps overrides)
#   imu (optional, simulated AHRS): rate (Hz), mount [x, y, z, yaw, pitch, roll] of imu_link in base_link,
#           attitude_noise, attitude_error (rad), attitude_time_constant (s), yaw_noise (rad), yaw_drift (rad/s),
#           yaw_random_walk (rad/sqrt(s)), gyro_noise_density (rad/s/sqrt(Hz)), gyro_bias (rad/s),
#           gyro_bias_random_walk (rad/s/sqrt(s)), accel_noise_density (m/s^2/sqrt(Hz)), accel_bias (m/s^2),
#           accel_bias_random_walk (m/s^2/sqrt(s))
#   water (optional): surface_z (m, scene frame), density (kg/m^3), surface_pressure (Pa)
#   pressure (optional, sensor at the base_link origin): rate (Hz), noise (Pa), offset (Pa)
#
# The paper's lab (Table 2, Section 5): a 5.79 x 8.67 x 2.30 m room, ten 0.224 m tag36h11 tags on the walls and the
# floor, ZED 2i left lens at 1280x720. Consecutive tag distances follow the paper's Table 3 measured column
# (0-1 2.82, 1-2 3.73, 2-3 2.62, 3-4 3.40, 4-5 2.60, 5-6 3.56, 6-7 2.43, 7-8 1.91, 8-9 1.29, 9-0 1.97 m) within 1 cm;
# the exact truth is in the generated <scene>_truth_map.yaml (tag centres sit 5 mm proud of the walls and the floor).
# Scene frame: origin at the floor's south-west corner, x east (5.79 m), y north (8.67 m), z up.
format: tagloc_scene/1
name: lab
seed: 11
start_time: 1000.0
camera:
  width: 1280
  height: 720
  fx: 523.9381
  fy: 523.9381
  cx: 643.8251
  cy: 340.0925
  distortion_model: plumb_bob
  D: [0.0, 0.0, 0.0, 0.0, 0.0]
  fps: 60
  exposure: 0.008
camera_mount: [0, 0, 0, -1.5708, 0, -1.5708]
family: tag36h11
tag_size: 0.224
reference_tag: 0
tags:  # on the south (S), east (E), north (N), west (W) walls 5 mm proud of the wall, and on the floor (F)
  - {id: 0, position: [1.322, 0.005, 1.279], rpy: [1.5525, 0.0046, 3.1325], illumination: {gain: 1.0, offset: 0, gradient: 0.05}}  # S
  - {id: 1, position: [4.135, 0.005, 1.481], rpy: [1.5781, 0.0132, 3.1113], illumination: {gain: 0.75, offset: 8, gradient: -0.15}}  # S
  - {id: 2, position: [5.785, 3.326, 1.144], rpy: [1.5368, 0.0353, -1.5876], illumination: {gain: 1.15, offset: 0, gradient: 0.1}}  # E
  - {id: 3, position: [5.785, 5.914, 1.553], rpy: [1.5522, 0.0519, -1.5729], illumination: {gain: 0.7, offset: 15, gradient: 0.12}}  # E
  - {id: 4, position: [3.816, 8.665, 1.301], rpy: [1.5943, -0.0025, 0.0097], illumination: {gain: 0.9, offset: 5, gradient: -0.3}}  # N
  - {id: 5, position: [1.240, 8.665, 0.944], rpy: [1.5464, 0.0141, 0.0257], illumination: {gain: 1.1, offset: -5, gradient: 0.0}}  # N
  - {id: 6, position: [0.005, 5.356, 1.335], rpy: [1.5724, 0.0253, 1.5828], illumination: {gain: 0.65, offset: 20, gradient: 0.1}}  # W
  - {id: 7, position: [0.005, 2.988, 0.790], rpy: [1.5404, 0.0270, 1.5772], illumination: {gain: 0.8, offset: 0, gradient: -0.1}}  # W
  - {id: 8, position: [1.141, 1.675, 0.005], rpy: [-0.0069, -0.0164, 0.5236], illumination: {gain: 1.15, offset: 10, gradient: 0.2}}  # F
  - {id: 9, position: [2.309, 1.128, 0.005], rpy: [0.0128, -0.0010, -1.0472], illumination: {gain: 0.7, offset: 0, gradient: -0.2}}  # F
surfaces:
  - {type: box_inside, min: [0, 0, 0], max: [5.79, 8.67, 2.30], albedo: 0.55, texture: 0.15, gradient: 0.04, clutter: 70}
  - {type: rectangle, position: [2.895, 4.335, 0.001], rpy: [0, 0, 0], size: [5.79, 8.67], albedo: 0.35, texture: 0.2, clutter: 25, texel: 0.01}  # floor
  - {type: rectangle, position: [2.895, 4.335, 2.299], rpy: [3.14159, 0, 0], size: [5.79, 8.67], albedo: 0.75, texture: 0.05, clutter: 12, texel: 0.02}  # ceiling
effects:
  noise_sigma: 2.0
  blur_sigma: 0.5
  vignetting: 0.15
  motion_blur: true
  supersample: 32
  exposure_gain: 255
  ink: 0.04
  paper: 0.88
registration:
  dwell: 2.2
  transit: 0.6
  transit_speed: 3.0
  jitter_translation: 0.003
  jitter_rotation: 0.003
  reach: {min: [0.3, 0.3, 0.4], max: [5.49, 8.37, 2.0]}
  min_tag_pixels: 35
  image_margin: 0.05
localisation:
  sway_roll: 0.03
  sway_pitch: 0.03
  sway_period: 7.0
  waypoints:
    - {t: 0, position: [2.7, 2.2, 1.2], look_at: [2.7, 0.0, 1.2]}
    - {t: 4, position: [3.6, 2.0, 1.3], look_at: [4.6, 0.0, 1.3]}
    - {t: 7, position: [4.0, 2.6, 1.2], look_at: [5.79, 2.0, 1.2]}
    - {t: 10, position: [3.9, 4.6, 1.3], look_at: [5.79, 4.6, 1.3]}
    - {t: 13, position: [4.2, 6.8, 1.3], look_at: [5.79, 7.6, 1.5]}
    - {t: 16, position: [3.5, 6.9, 1.2], look_at: [3.5, 8.67, 1.2]}
    - {t: 19, position: [2.5, 6.7, 1.2], look_at: [2.5, 8.67, 1.1]}
    - {t: 22, position: [1.6, 6.0, 1.3], look_at: [0.0, 6.0, 1.3]}
    - {t: 25, position: [1.9, 4.2, 1.2], look_at: [0.0, 4.2, 1.1]}
    - {t: 28, position: [2.2, 3.2, 1.5], look_at: [0.8, 1.6, 0.0]}
    - {t: 31, position: [2.4, 2.8, 1.3], look_at: [1.8, 0.0, 1.0]}
    - {t: 34, position: [2.8, 2.3, 1.2], look_at: [3.0, 0.0, 1.3]}
fixtures:
  registration_fps: 10
  localisation_fps: 10
# Simulated IMU and pressure sensor (a virtual water surface 0.7 m above the ceiling: the lab is dry).
imu:
  rate: 100
  mount: [0, 0, 0, 0, 0, 0]
water:
  surface_z: 3.0
  density: 1025
  surface_pressure: 101325
pressure:
  rate: 20
  noise: 150
  offset: 80
