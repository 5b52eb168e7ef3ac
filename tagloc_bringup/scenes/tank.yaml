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
# A closed containment tank: a round tank 6 m across with 2.5 m of turbid water, eight 0.20 m tags on the inside of
# the wall and four on the floor, seen by a wide-angle camera in an underwater housing (plumb_bob distortion).
# Scene frame: origin at the centre of the tank floor, z up, the water surface at z = 2.5.
format: tagloc_scene/1
name: tank
seed: 23
start_time: 1000.0
camera:
  width: 1280
  height: 720
  fx: 620.0
  fy: 620.0
  cx: 640.5
  cy: 361.2
  distortion_model: plumb_bob
  D: [-0.21, 0.045, 0.0005, -0.0003, 0.0]
  fps: 30
  exposure: 0.012
camera_mount: [0, 0, 0, -1.5708, 0, -1.5708]
family: tag36h11
tag_size: 0.20
reference_tag: 0
tags:
  - {id: 0, position: [2.995, 0.000, 1.000], rpy: [1.5882, 0.0000, -1.5708], illumination: {gain: 1.0, offset: 0, gradient: 0.1}}  # wall, 0 deg
  - {id: 1, position: [2.118, 2.118, 1.600], rpy: [1.5446, 0.0000, -0.7854], illumination: {gain: 0.8, offset: 6, gradient: -0.1}}  # wall, 45 deg
  - {id: 2, position: [0.000, 2.995, 0.800], rpy: [1.5795, 0.0000, 0.0000], illumination: {gain: 1.1, offset: 0, gradient: 0.15}}  # wall, 90 deg
  - {id: 3, position: [-2.118, 2.118, 1.400], rpy: [1.6057, 0.0000, 0.7854], illumination: {gain: 0.9, offset: 4, gradient: 0.0}}  # wall, 135 deg
  - {id: 4, position: [-2.995, 0.000, 1.100], rpy: [1.5533, 0.0000, 1.5708], illumination: {gain: 0.75, offset: 8, gradient: 0.1}}  # wall, 180 deg
  - {id: 5, position: [-2.118, -2.118, 1.700], rpy: [1.5708, 0.0000, 2.3562], illumination: {gain: 1.05, offset: 0, gradient: -0.15}}  # wall, 225 deg
  - {id: 6, position: [0.000, -2.995, 0.900], rpy: [1.5970, 0.0000, 3.1416], illumination: {gain: 0.95, offset: 0, gradient: 0.05}}  # wall, 270 deg
  - {id: 7, position: [2.118, -2.118, 1.300], rpy: [1.5621, 0.0000, 3.9270], illumination: {gain: 0.85, offset: 5, gradient: -0.05}}  # wall, 315 deg
  - {id: 8, position: [1.455, -1.221, 0.005], rpy: [0.0, 0.0, 0.3491], illumination: {gain: 1.1, offset: 0, gradient: 0.1}}  # floor
  - {id: 9, position: [-0.342, -0.940, 0.005], rpy: [0.0, 0.0, -1.2217], illumination: {gain: 0.9, offset: 5, gradient: -0.1}}  # floor
  - {id: 10, position: [-0.300, 0.520, 0.005], rpy: [0.0, 0.0, 0.7854], illumination: {gain: 1.0, offset: 0, gradient: 0.0}}  # floor
  - {id: 11, position: [1.472, 0.850, 0.005], rpy: [0.0, 0.0, 2.7925], illumination: {gain: 0.8, offset: 0, gradient: 0.15}}  # floor
surfaces:
  - {type: cylinder_inside, centre: [0, 0], radius: 3.0, min_z: 0.0, max_z: 2.5, albedo: 0.6, texture: 0.12, gradient: 0.05, clutter: 30}
  - {type: rectangle, position: [0, 0, 0.001], rpy: [0, 0, 0], size: [6.0, 6.0], albedo: 0.4, texture: 0.25, clutter: 10}  # floor (inside the wall)
  - {type: rectangle, position: [0, 0, 2.499], rpy: [3.14159, 0, 0], size: [6.0, 6.0], albedo: 0.95, texture: 0.15, texel: 0.02}  # water surface from below
effects:
  noise_sigma: 3.0
  blur_sigma: 0.8
  vignetting: 0.35
  motion_blur: true
  supersample: 32
  exposure_gain: 230
  ink: 0.05
  paper: 0.85
  water: {attenuation: 0.22, backscatter: 70, turbidity: 0.12, scatter_sigma: 3.0}
registration:
  dwell: 2.2
  transit: 0.8
  transit_speed: 1.5
  jitter_translation: 0.004
  jitter_rotation: 0.004
  min_tag_pixels: 35
  image_margin: 0.06
localisation:
  sway_roll: 0.04
  sway_pitch: 0.04
  sway_period: 6.0
  waypoints:
    - {t: 0, position: [1.28, -0.23, 1.20], look_at: [2.90, 0.78, 1.20]}
    - {t: 3, position: [1.22, 0.44, 1.20], look_at: [2.12, 2.12, 1.20]}
    - {t: 6, position: [0.84, 1.00, 1.50], look_at: [0.78, 2.90, 1.20]}
    - {t: 9, position: [0.23, 1.28, 1.20], look_at: [-0.78, 2.90, 1.20]}
    - {t: 12, position: [-0.44, 1.22, 1.20], look_at: [-2.12, 2.12, 1.20]}
    - {t: 15, position: [-1.00, 0.84, 1.00], look_at: [-0.23, 0.19, 2.50]}
    - {t: 18, position: [-1.28, 0.23, 1.50], look_at: [-2.90, -0.78, 1.20]}
    - {t: 21, position: [-1.22, -0.44, 1.20], look_at: [-2.12, -2.12, 1.20]}
    - {t: 24, position: [-0.84, -1.00, 1.20], look_at: [-0.78, -2.90, 1.20]}
    - {t: 27, position: [-0.23, -1.28, 1.20], look_at: [0.77, -0.64, 0.00]}
    - {t: 30, position: [0.44, -1.22, 1.50], look_at: [2.12, -2.12, 1.20]}
    - {t: 33, position: [1.00, -0.84, 1.20], look_at: [2.90, -0.78, 1.20]}
    - {t: 36, position: [1.28, -0.23, 1.20], look_at: [2.90, 0.78, 1.20]}
fixtures:
  registration_fps: 10
  localisation_fps: 10
# Simulated IMU (mounted 90 degrees turned and off the vehicle origin, so that the tf chain matters) and pressure
# sensor; fresh water up to the surface at z = 2.5.
imu:
  rate: 200
  mount: [0.05, -0.03, 0.10, 1.5708, 0, 0]
water:
  surface_z: 2.5
  density: 1000
  surface_pressure: 101325
pressure:
  rate: 20
  noise: 150
  offset: -120
