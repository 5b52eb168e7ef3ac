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
# A rigid frame inside a fish-farm net pen: a 2 m wide steel frame hanging from 1.2 m to 7.3 m depth, carrying eight
# 0.15 m tags on four crossbars (2, 3.5, 5 and 6.5 m deep) and two on a side arm turned 40 degrees; dark, strongly
# attenuating water; the net (a 16 m wide cylinder of mesh) fades into the backscatter.
# Scene frame: origin at the water surface above the frame, z up (depths are negative z), x towards the camera side.
format: tagloc_scene/1
name: netpen_frame
seed: 37
start_time: 1000.0
camera:
  width: 1280
  height: 720
  fx: 700.0
  fy: 700.0
  cx: 639.5
  cy: 359.5
  distortion_model: plumb_bob
  D: [-0.08, 0.012, 0.0, 0.0, 0.0]
  fps: 30
  exposure: 0.015
camera_mount: [0, 0, 0, -1.5708, 0, -1.5708]
family: tag36h11
tag_size: 0.15
reference_tag: 0
tags:
  - {id: 0, position: [0.000, -0.500, -2.000], rpy: [1.5848, 0.0098, 1.5708], illumination: {gain: 1.25, offset: 0, gradient: 0.1}}  # 2 m deep
  - {id: 1, position: [0.000, 0.500, -2.000], rpy: [1.5499, -0.0147, 1.5708], illumination: {gain: 1.25, offset: 0, gradient: 0.1}}
  - {id: 2, position: [0.000, 0.500, -3.500], rpy: [1.5778, 0.0049, 1.5708], illumination: {gain: 1.0, offset: 0, gradient: -0.1}}  # 3.5 m
  - {id: 3, position: [0.000, -0.500, -3.500], rpy: [1.5970, 0.0183, 1.5708], illumination: {gain: 1.0, offset: 0, gradient: -0.1}}
  - {id: 4, position: [0.000, -0.500, -5.000], rpy: [1.5603, -0.0073, 1.5708], illumination: {gain: 0.8, offset: 0, gradient: 0.15}}  # 5 m
  - {id: 5, position: [0.000, 0.500, -5.000], rpy: [1.5882, 0.0122, 1.5708], illumination: {gain: 0.8, offset: 0, gradient: 0.15}}
  - {id: 6, position: [0.000, 0.500, -6.500], rpy: [1.5464, -0.0171, 1.5708], illumination: {gain: 0.65, offset: 0, gradient: 0.0}}  # 6.5 m
  - {id: 7, position: [0.000, -0.500, -6.500], rpy: [1.5760, 0.0037, 1.5708], illumination: {gain: 0.65, offset: 0, gradient: 0.0}}
  - {id: 8, position: [0.250, 1.450, -2.750], rpy: [1.5708, 0.0, 2.2689], illumination: {gain: 1.1, offset: 0, gradient: 0.1}}  # side arm
  - {id: 9, position: [0.250, 1.450, -4.250], rpy: [1.5708, 0.0, 2.2689], illumination: {gain: 0.9, offset: 0, gradient: 0.1}}  # side arm
surfaces:
  - {type: cylinder_inside, centre: [-2.0, 0.0], radius: 8.0, min_z: -15.0, max_z: 0.0, albedo: 0.35, texture: 0.1, gradient: 0.015, mesh: 0.08, texel: 0.01}  # the net
  - {type: rectangle, position: [-0.02, -1.0, -4.25], rpy: [1.5708, 0, 1.5708], size: [0.08, 6.1], albedo: 0.65, texture: 0.2}  # frame uprights
  - {type: rectangle, position: [-0.02, 1.0, -4.25], rpy: [1.5708, 0, 1.5708], size: [0.08, 6.1], albedo: 0.65, texture: 0.2}
  - {type: rectangle, position: [-0.02, 0.0, -1.2], rpy: [1.5708, 0, 1.5708], size: [2.08, 0.08], albedo: 0.65, texture: 0.2}
  - {type: rectangle, position: [-0.02, 0.0, -7.3], rpy: [1.5708, 0, 1.5708], size: [2.08, 0.08], albedo: 0.65, texture: 0.2}
  - {type: rectangle, position: [-0.01, 0.0, -2.0], rpy: [1.5708, 0, 1.5708], size: [2.0, 0.22], albedo: 0.55, texture: 0.2}  # crossbars
  - {type: rectangle, position: [-0.01, 0.0, -3.5], rpy: [1.5708, 0, 1.5708], size: [2.0, 0.22], albedo: 0.55, texture: 0.2}
  - {type: rectangle, position: [-0.01, 0.0, -5.0], rpy: [1.5708, 0, 1.5708], size: [2.0, 0.22], albedo: 0.55, texture: 0.2}
  - {type: rectangle, position: [-0.01, 0.0, -6.5], rpy: [1.5708, 0, 1.5708], size: [2.0, 0.22], albedo: 0.55, texture: 0.2}
  - {type: rectangle, position: [0.243, 1.442, -3.5], rpy: [1.5708, 0, 2.2689], size: [0.3, 2.4], albedo: 0.6, texture: 0.2}  # side arm
effects:
  noise_sigma: 3.5
  blur_sigma: 0.7
  vignetting: 0.4
  motion_blur: true
  supersample: 32
  exposure_gain: 255
  ink: 0.05
  paper: 0.85
  water: {attenuation: 0.45, backscatter: 35, turbidity: 0.25, scatter_sigma: 4.0}
registration:
  pairs: [[0, 1], [1, 2], [2, 3], [3, 0], [3, 4], [4, 5], [5, 6], [6, 7], [7, 4], [1, 8], [8, 9], [9, 5]]
  dwell: 2.2
  transit: 0.8
  transit_speed: 1.0
  jitter_translation: 0.004
  jitter_rotation: 0.004
  reach: {min: [0.8, -2.0, -7.5], max: [3.5, 2.5, -1.0]}
  min_tag_pixels: 35
  image_margin: 0.06
localisation:
  sway_roll: 0.03
  sway_pitch: 0.05
  sway_period: 8.0
  waypoints:
    - {t: 0, position: [2.2, -0.3, -2.3], look_at: [0.0, 0.0, -2.6]}
    - {t: 4, position: [2.0, 0.6, -3.2], look_at: [0.0, 0.4, -3.4]}
    - {t: 8, position: [1.8, 1.2, -3.6], look_at: [0.2, 1.4, -3.6]}
    - {t: 11, position: [2.3, 0.8, -4.6], look_at: [0.0, 0.2, -5.0]}
    - {t: 14, position: [2.6, -0.2, -5.8], look_at: [0.0, -0.2, -6.0]}
    - {t: 17, position: [2.4, -1.6, -5.5], look_at: [4.0, -6.0, -5.5]}
    - {t: 20, position: [2.0, -0.8, -4.5], look_at: [0.0, -0.5, -4.6]}
    - {t: 24, position: [1.6, 0.0, -3.0], look_at: [0.0, 0.0, -2.8]}
    - {t: 28, position: [2.5, 0.2, -2.0], look_at: [0.0, 0.0, -2.0]}
fixtures:
  registration_fps: 10
  localisation_fps: 10
# Simulated IMU and pressure sensor; sea water, the surface at z = 0.
imu:
  rate: 100
  mount: [0, 0, 0, 0, 0, 0]
water:
  surface_z: 0.0
  density: 1025
  surface_pressure: 101325
pressure:
  rate: 20
  noise: 150
  offset: 200
