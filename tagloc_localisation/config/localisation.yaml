# tagloc localisation nodelet parameters (private namespace /tagloc_localisation), loaded by localisation.launch.
# Schema: <name>: <value>   # type, unit, default. 0 disables a gate. Every value is checked at start; a bad one stops
# the nodelet (NODELET_FATAL naming it) without taking the manager down. Frames, map_path and the family come from the
# launch args (world_frame, base_frame, camera_frame, map_path, tag_family, tag_size).

# --- outputs ---
publish_tf: true              # bool: broadcast world_frame -> base_frame (or -> odom_frame when set)
odom_frame: ""                # string: empty = no odom frame; set = publish world -> odom (REP-105)
path_max_length: 10000        # int, poses kept in ~path (0 = unbounded)
path_publish_rate: 2.0        # double, Hz: ~path is republished at most this often (when it changed), not per pose
queue_size: 5                 # int, images queued by the subscriber (>= 1)
diagnostics_min_rate: 1.0     # double, Hz: input/output rate below this is a diagnostics warning

# --- estimator ---
estimator: fused              # string: fused (all map tags' corners, least squares) | best_tag (paper Eq. 6 + Eq. 5)
corner_sigma: 0.0             # double, pixels: 0 = each corner's covariance from the corner-noise model (the edge
                              # fit's own scatter plus a size and obliquity term, calibrated on the synthetic scenes);
                              # > 0 = this std per image axis for every corner instead
outlier_threshold: 3.0        # double, pixels: fused drops a tag whose corners are farther (RMS) from the fused pose
hypothesis_gate: 15.0         # double, pixels: a tag counts as consistent with a single-tag start below this RMS
hypothesis_chi2: 26.1         # double, chi-square(8): ... or when its corners are where that start, with its own
                              # covariance, predicts them (99.9 %)
tag_noise_test: 0.99          # double, probability 0..1 (0 = off): with two or more tags in a pose, a tag whose
                              # corners disagree with it beyond this quantile of chi-square (its redundancy) has its
                              # corner noise scaled up to match (a smeared or small far tag the model under-predicts)
max_hypotheses: 4             # int: best distinct single-tag starts refined per image (fused)
max_iterations: 20            # int: Ceres iterations per solve
decisive_chi2: 9.2            # double, chi-square: a candidate pose the image makes this much less likely than the
                              # best (100:1) is rejected, whatever the history says
prior_max_age: 1.0            # double, s: a hypothesis track not continued for this long ends (0 = no tracks)
prior_translation_sigma: 0.1  # double, m: motion between consecutive images for a candidate to continue a track
prior_rotation_sigma: 0.1     # double, rad
evidence_time: 3.0            # double, s: memory of a track's accumulated evidence
max_alternative_probability: 0.01  # double 0..1: a pose whose other candidates keep more probability is refused
lone_tag_sigma_points: true  # bool: a pose on one tag gets its covariance through the exact map (sigma points)
motion_filter: true           # bool, fused: ~pose from a constant-velocity filter over the images' poses (false: each image alone)
motion_acceleration_noise: 1.0          # double, m/s^2/sqrt(Hz): the vehicle's white acceleration
motion_angular_acceleration_noise: 1.0  # double, rad/s^2/sqrt(Hz)
motion_gate: 22.5             # double, chi-square (6 dof): an image this far from the prediction restarts the filter
motion_max_gap: 1.0           # double, s: an image this long after the last pose restarts the filter

# --- the vehicle's attitude sensor (used with a map that has gravity: registration with an IMU) ---
imu_topic: ""                 # string: sensor_msgs/Imu topic ("" = not used; the launch's `imu` arg sets it)
pressure_topic: ""            # string: sensor_msgs/FluidPressure topic (the launch's `pressure` arg; with imu_topic: depth in ~odometry)
imu_max_gap: 0.1              # double > 0, s: IMU samples further apart are not interpolated (no prior for the image)
imu_attitude_sigma: 0.0035    # double > 0, rad: the IMU's roll/pitch error (0.2 deg)
imu_heading_noise: 0.0035     # double > 0, rad: the IMU's yaw noise from one sample to the next
imu_heading_random_walk: 0.001  # double >= 0, rad/sqrt(s): how fast the tie of the IMU's yaw to the world's loses trust
heading_tie_sigma: 0.0087     # double > 0, rad: a pose ties the IMU's yaw to the world's only when its heading is this sure
heading_max_sigma: 0.035      # double >= 0, rad: a tie less sure than this gives no heading (gravity still used)
attitude_gate: 16.0           # double > 0, chi-square: a prior that no candidate pose agrees with is left out
refuse_attitude_conflict: true  # bool: ... and then no pose for that image (false: the corners' own pose)
# --- ~odometry: the IMU's gyro and accelerometer between images, corrected by each pose and the depth ---
odometry: true                # bool: with imu_topic, publish ~odometry at the IMU's rate
odometry_tf: false            # bool: with publish_tf, the tf comes from ~odometry (IMU rate) instead of ~pose
pose_from_odometry: true      # bool: while ~odometry runs, ~pose is its estimate at the image's stamp (false: the image's own)
predicted_pose_max_sigma: 0.01  # double >= 0, m: an image without a pose whose map tags the odometry puts in view gets its prediction as ~pose when its position sigma is at most this (0 = never)
gyro_noise: 0.0002            # double > 0, rad/s/sqrt(Hz): the gyro's white noise density
accel_noise: 0.003            # double > 0, m/s^2/sqrt(Hz): the accelerometer's (300 ug/sqrt(Hz))
gyro_bias_random_walk: 0.00005  # double >= 0, rad/s/sqrt(s)
accel_bias_random_walk: 0.0005  # double >= 0, m/s^2/sqrt(s)
gyro_bias_sigma: 0.01         # double > 0, rad/s: the gyro bias before the first pose
accel_bias_sigma: 0.1         # double > 0, m/s^2: the accelerometer bias before the first pose
odometry_velocity_sigma: 0.5  # double > 0, m/s: the velocity when the filter starts
odometry_pose_gate: 22.5      # double > 0, chi-square (6 dof): a pose further from the prediction is refused
odometry_max_rejections: 10   # int >= 1: poses refused in a row after which the filter restarts from the last
odometry_restart_tags: 2      # int >= 0: two refused poses from this many tags, none accepted between, restart the filter's pose (0: never)
odometry_max_dead_reckoning: 10.0  # double > 0, s: without an accepted pose for this long, ~odometry stops
odometry_max_position_sigma: 0.5   # double > 0, m: a position less sure than this (any axis) stops ~odometry
imu_max_angular_rate: 34.9    # double > 0, rad/s: a reading at the gyro's full scale (2000 deg/s) stops ~odometry (until the next pose)
imu_max_acceleration: 156.9   # double > 0, m/s^2: a reading at the accelerometer's full scale (16 g) stops ~odometry (until the next pose)
odometry_max_delay: 0.5       # double >= 0, s: how late a pose or depth may arrive behind the newest IMU sample
water_density: 1025.0         # double > 0, kg/m^3
surface_pressure: 101325.0    # double >= 0, Pa: the pressure at the water surface
pressure_sigma: 150.0         # double > 0, Pa: the pressure sensor's noise (1.5 cm of sea water)
pressure_offset_sigma: 500.0  # double >= 0, Pa: the sensor's offset against the map's reference_depth at the first start (its bias, the weather since the registration; 5 cm of water): the poses refine it
pressure_gate: 16.0           # double > 0, chi-square (1 dof): a depth further from the prediction is refused
depth_offset_random_walk: 0.001  # double >= 0, m/sqrt(s): drift of the depth reading's offset (weather, tide)
                                  # (no pose) instead of published with the mixture covariance; 1 = never refused
eq6_distance_scale: 1.0       # double, m: Eq. 6 score = distance / this + viewing angle / eq6_angle_scale
eq6_angle_scale: 0.5          # double, rad

# --- quality gates on each detection ---
min_decision_margin: 0.0      # double: AprilTag decision margin below this = not used
max_tag_reprojection_error: 3.0  # double, pixels: RMS error of the tag's own best pose above this = not used
max_distance: 0.0             # double, m
max_viewing_angle: 0.0        # double, rad (0 = frontal)
min_border_distance: 3.0      # double, pixels: a corner nearer the image border = not used (tag cut by the border)

# --- detector (libapriltag) ---
quad_decimate: 2.0            # double >= 1: quads found on an image decimated by this (corners refined at full size)
quad_sigma: 0.0               # double, pixels: Gaussian blur before quad finding
refine_edges: true            # bool: libapriltag snaps its edges to the full-resolution gradients
refine_corners: true          # bool: then tagloc re-fits the edges until the corners converge (3x smaller corner
                              # error on the synthetic scenes, and windows give the full frame's corners exactly)
decode_sharpening: 0.25       # double
nthreads: 1                   # int >= 1 (2 threads measured no faster on this 2-core machine: docs/PERFORMANCE.md;
                              # > 1 risks a random crash: Debian's libapriltag 3.3.0 has a race in its worker pool)
max_hamming: 0                # int 0..3: corrected bits accepted

# Tracking detector (tag_tracker.h, docs/PERFORMANCE.md): map tags are searched in windows around where they are
# predicted from the last poses (constant velocity) and the map. The full frame (quad_decimate above) runs in the
# image callback only when no recent pose is known or the windows find no map tag; otherwise on a search thread of the
# nodelet, in the background, every tracking_search_period s or tracking_full_frame_every frames, whichever comes
# first (its tags not covered by the prediction get windows in the next frame).
tracking: true                # bool: false = every frame is a full-frame detection
tracking_full_frame_every: 60 # int >= 0, frames: a background full-frame search at least this often (0 = by time only)
tracking_search_period: 0.8   # double >= 0, s: ... and at least this often (0 = by frames only); a tag entering
                              # the view is found within this + one search (~20 ms) when not predicted from the map
tracking_quad_decimate: 2.0   # double >= 1: quad_decimate inside the windows (1 = full resolution: 3x slower, and
                              # with refine_corners the same corners, docs/PERFORMANCE.md)
tracking_small_tag: 48.0      # double >= 0, pixels: a window with a tag predicted smaller than this is searched at
                              # full resolution (decimation loses far tags; 0 = never)
tracking_margin: 0.5          # double >= 0: window = predicted box grown by this fraction of its size on each side
tracking_min_margin: 16.0     # double >= 0, pixels: ... and by at least this
tracking_max_age: 0.5         # double > 0, s: an older last pose is not used for prediction
tracking_acquisition_decimate: 0.0  # double, 0 or >= 1: quad_decimate of the acquisition (nothing tracked), then quad_decimate when it finds no map tag; 0 = quad_decimate only
