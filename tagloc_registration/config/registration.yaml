# tagloc registration nodelet parameters (private namespace /tagloc_registration).
# Schema: every key optional; value = default. Units: metres, seconds (ROS time: sim time when /clock is
# played), radians, pixels. A missing key takes the default shown; a key of the wrong type or out of range stops the
# nodelet with a FATAL message naming it (no subscription is made).

# --- tags and map --------------------------------------------------------------------------------------------------
tag_family: tag36h11          # AprilTag family (tag36h11, tag25h9, tag16h5, tagStandard41h12, ...)
tag_size: 0.224               # m, outer edge of the black border, every tag
reference_tag: 0              # id whose frame is the world frame (H_ref^world = identity)
world_frame: map              # tf parent of the tag_<id> frames and of ~markers
camera_frame: camera_optical_frame  # the images' expected header frame_id (the launch's camera_frame arg, child of
                              # the camera-mount tf). Only checked: images in another frame are reported once (log
                              # and diagnostics); "" = no check
base_frame: base_link         # vehicle body frame; the pressure sensor sits at its origin (tf camera <- base_frame)
# map_path: ~/.ros/tagloc_map.yaml   # file written by ~save_map with an empty path (default $HOME/.ros/tagloc_map.yaml)

# --- register_pair -------------------------------------------------------------------------------------------------
min_frames: 15                # frames with both tags passing the gates averaged per call (request 0 = this)
timeout: 5.0                  # s of ROS time a call waits for them (request 0 = this)
clock_stall_timeout: 10.0     # s of wall time with ROS time standing still (paused bag) before a call gives up
queue_size: 5                 # image subscriber queue
preview_rate: 5.0             # Hz (wall time), images processed for ~detections while no call runs (only while
                              # ~detections has a subscriber); 0 = off. During a call every image is processed

# --- per-frame quality gates (each tag of the pair, each frame) ------------------------------------------------------
max_hamming: 0                # corrected bits accepted (0..3); also the detector's limit
min_decision_margin: 30.0     # AprilTag decoder margin
max_reprojection_error: 1.5   # px, RMS corner error of the chosen planar solution
max_ambiguity_ratio: 1.0      # best/alt planar-solution error; near 1 the two solutions tie. 1.0 keeps ambiguous views:
                              # the planar solution of each frame is then chosen by the consensus of all frames
max_viewing_angle: 1.2217     # rad (70 deg) between the tag normal and the ray to the camera
min_distance: 0.2             # m, camera to tag centre
max_distance: 6.0             # m
image_border: 2.0             # px, every corner at least this far inside the image

# --- pair estimate ---------------------------------------------------------------------------------------------------
max_translation_std: 0.10     # m, per-frame spread of T_parent_child above this fails the call
max_rotation_std: 0.0524      # rad (3 deg), same for rotation
outlier_mad_k: 4.0            # frames beyond k * 1.4826 * MAD of the median are dropped
min_inlier_fraction: 0.5      # fewer inliers than this fraction of min_frames fails the call
corner_sigma: 0.0             # px, corner noise for the Cramer-Rao bound; 0 = estimated from the residuals
repeat_max_mahalanobis: 6.0   # a repeat whose new frames differ from the edge by more std devs fails
pose_graph: true              # least squares over all edges when they form loops (else Eq. 4 chain only)

# --- the vehicle's IMU and pressure sensor (gravity and the reference tag's depth in the map) -----------------------
imu_topic: ""                 # sensor_msgs/Imu (orientation in a gravity-aligned frame, arbitrary yaw); "" = not used
pressure_topic: ""            # sensor_msgs/FluidPressure (Pa) of a sensor at base_frame's origin; "" = not used
water_density: 1025.0         # kg/m^3 (sea water; 1000 fresh water)
surface_pressure: 101325.0    # Pa at the water surface
imu_attitude_sigma: 0.0035    # rad (0.2 deg), white attitude noise of the IMU per axis
imu_attitude_bias_sigma: 0.0017  # rad (0.1 deg), constant tilt error of the IMU and its mount (does not average out)
imu_correlation_time: 1.0     # s, images closer in time than this count as one independent attitude sample
imu_max_gap: 0.1              # s, longest gap between IMU messages interpolated across (else the image has none)
pressure_sigma: 150.0         # Pa (about 1.5 cm of sea water), pressure noise
pressure_max_gap: 0.5         # s, same for pressure messages

# --- detector (libapriltag) ------------------------------------------------------------------------------------------
quad_decimate: 2.0            # >= 1; 2 is several times faster than 1 on noisy 720p frames (docs/PERFORMANCE.md)
quad_sigma: 0.0               # px, Gaussian blur before quad finding
refine_edges: true
refine_corners: true          # tagloc's converged edge fit after libapriltag (docs/CORE.md, detector)
decode_sharpening: 0.25
nthreads: 1                   # >= 1, detector threads (the name the localisation nodelet uses; > 1 risks a random
                              # crash: Debian's libapriltag 3.3.0 has a race in its worker pool)
# image_transport: raw        # transport of camera/image_raw (TransportHints read from this private namespace)
