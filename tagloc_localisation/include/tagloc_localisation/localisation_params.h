/**
 * @file localisation_params.h
 * @brief Every parameter of the localisation nodelet (ROS-free): one struct whose member initialisers are the
 * defaults (config/localisation.yaml and the package README list the same values, which a test checks), the one list
 * of parameter names (visitParameters), their validation and the values derived from them.
 *
 * Units: metres, seconds, radians, pixels, Hz.
 */
#pragma once

#include <string>
#include <vector>

#include "tagloc_localisation/attitude.h"
#include "tagloc_localisation/detector.h"
#include "tagloc_localisation/fused_pose.h"
#include "tagloc_localisation/odometry_filter.h"
#include "tagloc_localisation/parameter_error.h"
#include "tagloc_localisation/tag_tracker.h"

namespace tagloc
{
/// All parameters of the localisation nodelet (private namespace).
struct LocalisationParams
{
  std::string map_path;  ///< empty: the wrapper fills in the default ($HOME/.ros/tagloc_map.yaml)
  std::string world_frame = "map";
  std::string base_frame = "base_link";
  std::string camera_frame = "camera_optical_frame";
  std::string odom_frame;  ///< empty: publish world -> base
  bool publish_tf = true;
  double tag_size = 0.224;  ///< metres, for detected tags that are not in the map (reported only)
  int queue_size = 5;
  int path_max_length = 10000;        ///< poses kept in ~path (0 = unbounded)
  double path_publish_rate = 2.0;     ///< Hz: ~path is republished at most this often (when it changed)
  double diagnostics_min_rate = 1.0;  ///< Hz: input/output rate below this is a diagnostics warning
  std::string estimator = "fused";    ///< "fused" or "best_tag"; finalise() sets localiser.estimator from it
  DetectorParams detector;            ///< the full-frame detector
  TagTrackerParams tracker;
  LocaliserParams localiser;
  /// The vehicle's attitude sensor (attitude.h): sensor_msgs/Imu topic, empty = not used; with a map that has
  /// gravity, its attitude at each image's stamp is the fused estimator's prior.
  std::string imu_topic;
  /// sensor_msgs/FluidPressure topic: with imu_topic, its depth corrects ~odometry.
  std::string pressure_topic;
  double imu_max_gap = 0.1;     ///< s: IMU samples further apart than this are not interpolated between
  AttitudeAidingParams aiding;  ///< noise of the IMU's attitude, the heading tie
  bool odometry = true;         ///< with imu_topic: ~odometry (odometry_filter.h) at the IMU's rate
  bool odometry_tf = false;     ///< with publish_tf: the tf from ~odometry (IMU rate) instead of from ~pose
  /// while ~odometry runs: ~pose is its estimate at the image's stamp (false: the image's own estimate)
  bool pose_from_odometry = true;
  /// m: with pose_from_odometry, an image that gave no pose although the odometry's prediction puts a map tag wholly
  /// in it gets the prediction as ~pose when its position sigma (largest, any direction) is at most this (0 = never)
  double predicted_pose_max_sigma = 0.01;
  double water_density = 1025.0;       ///< kg/m^3
  double surface_pressure = 101325.0;  ///< Pa
  double pressure_sigma = 150.0;       ///< Pa: the pressure sensor's noise (1.5 cm of sea water)
  /// Pa: the pressure sensor's offset against the map's reference depth when the odometry first starts (its bias,
  /// the surface pressure's change since the registration), on top of the map's sigma; the poses refine it
  double pressure_offset_sigma = 500.0;
  OdometryFilterParams odometry_filter;  ///< max_imu_gap and gravity are set by finalise()
};

/**
 * @brief Calls visit(name, member) for every parameter read from the private namespace, in the order of
 * config/localisation.yaml's sections. The one list of parameter names: the wrapper reads them with it, the tests
 * compare the defaults with the YAML file and the README with it. Members are std::string, double, int or bool.
 */
template <class Visitor>
void visitParameters(LocalisationParams& p, Visitor&& visit)
{
  visit("map_path", p.map_path);
  visit("world_frame", p.world_frame);
  visit("base_frame", p.base_frame);
  visit("camera_frame", p.camera_frame);
  visit("odom_frame", p.odom_frame);
  visit("publish_tf", p.publish_tf);
  visit("tag_size", p.tag_size);
  visit("queue_size", p.queue_size);
  visit("path_max_length", p.path_max_length);
  visit("path_publish_rate", p.path_publish_rate);
  DetectorParams& d = p.detector;
  visit("tag_family", d.family);
  visit("quad_decimate", d.quad_decimate);
  visit("quad_sigma", d.quad_sigma);
  visit("refine_edges", d.refine_edges);
  visit("refine_corners", d.refine_corners);
  visit("decode_sharpening", d.decode_sharpening);
  visit("nthreads", d.nthreads);
  visit("max_hamming", d.max_hamming);
  TagTrackerParams& tr = p.tracker;
  visit("tracking", tr.enabled);
  visit("tracking_full_frame_every", tr.full_frame_every);
  visit("tracking_search_period", tr.search_period);
  visit("tracking_quad_decimate", tr.window_quad_decimate);
  visit("tracking_small_tag", tr.small_tag_px);
  visit("tracking_margin", tr.margin_fraction);
  visit("tracking_min_margin", tr.min_margin_px);
  visit("tracking_max_age", tr.max_prediction_age);
  visit("tracking_acquisition_decimate", tr.acquisition_quad_decimate);
  LocaliserParams& l = p.localiser;
  visit("estimator", p.estimator);
  visit("corner_sigma", l.corner_sigma_px);
  visit("min_decision_margin", l.min_decision_margin);
  visit("max_tag_reprojection_error", l.max_tag_reprojection_px);
  visit("max_distance", l.max_distance);
  visit("max_viewing_angle", l.max_viewing_angle);
  visit("min_border_distance", l.min_border_distance_px);
  visit("outlier_threshold", l.outlier_threshold_px);
  visit("hypothesis_gate", l.hypothesis_gate_px);
  visit("hypothesis_chi2", l.hypothesis_chi2);
  visit("tag_noise_test", l.tag_noise_test);
  visit("prior_max_age", l.prior_max_age);
  visit("prior_translation_sigma", l.prior_translation_sigma);
  visit("prior_rotation_sigma", l.prior_rotation_sigma);
  visit("decisive_chi2", l.decisive_chi2);
  visit("evidence_time", l.evidence_time);
  visit("eq6_distance_scale", l.weights.distance_scale);
  visit("eq6_angle_scale", l.weights.angle_scale);
  visit("max_alternative_probability", l.max_alternative_probability);
  visit("lone_tag_sigma_points", l.lone_tag_sigma_points);
  visit("motion_filter", l.motion_filter);
  visit("motion_acceleration_noise", l.motion.acceleration_noise);
  visit("motion_angular_acceleration_noise", l.motion.angular_acceleration_noise);
  visit("motion_gate", l.motion.gate_chi2);
  visit("motion_max_gap", l.motion.max_gap);
  visit("max_iterations", l.max_iterations);
  visit("max_hypotheses", l.max_hypotheses);
  visit("imu_topic", p.imu_topic);
  visit("pressure_topic", p.pressure_topic);
  visit("imu_max_gap", p.imu_max_gap);
  visit("imu_attitude_sigma", p.aiding.tilt_sigma);
  visit("imu_heading_noise", p.aiding.heading_noise);
  visit("imu_heading_random_walk", p.aiding.heading_random_walk);
  visit("heading_tie_sigma", p.aiding.heading_tie_sigma);
  visit("heading_max_sigma", p.aiding.heading_max_sigma);
  visit("attitude_gate", l.attitude_gate_chi2);
  visit("refuse_attitude_conflict", l.refuse_attitude_conflict);
  OdometryFilterParams& o = p.odometry_filter;
  visit("odometry", p.odometry);
  visit("odometry_tf", p.odometry_tf);
  visit("pose_from_odometry", p.pose_from_odometry);
  visit("predicted_pose_max_sigma", p.predicted_pose_max_sigma);
  visit("gyro_noise", o.gyro_noise);
  visit("accel_noise", o.accel_noise);
  visit("gyro_bias_random_walk", o.gyro_bias_random_walk);
  visit("accel_bias_random_walk", o.accel_bias_random_walk);
  visit("gyro_bias_sigma", o.gyro_bias_sigma);
  visit("accel_bias_sigma", o.accel_bias_sigma);
  visit("odometry_velocity_sigma", o.initial_velocity_sigma);
  visit("odometry_pose_gate", o.pose_gate_chi2);
  visit("odometry_max_rejections", o.max_rejections);
  visit("odometry_restart_tags", o.restart_tags);
  visit("odometry_max_dead_reckoning", o.max_dead_reckoning);
  visit("odometry_max_position_sigma", o.max_position_sigma);
  visit("odometry_max_delay", o.max_delay);
  visit("imu_max_angular_rate", o.max_angular_rate);
  visit("imu_max_acceleration", o.max_acceleration);
  visit("water_density", p.water_density);
  visit("surface_pressure", p.surface_pressure);
  visit("pressure_sigma", p.pressure_sigma);
  visit("pressure_offset_sigma", p.pressure_offset_sigma);
  visit("pressure_gate", o.depth_gate_chi2);
  visit("depth_offset_random_walk", o.depth_offset_random_walk);
  visit("diagnostics_min_rate", p.diagnostics_min_rate);
}

/// Every out-of-range parameter, in visitParameters() order (empty: all valid). Detector::create's checks come on top.
std::vector<ParameterError> checkParameters(const LocalisationParams& p);

/// Sets the values derived from others: localiser.estimator from estimator, odometry_filter.max_imu_gap from
/// imu_max_gap, odometry_filter.depth_offset_sigma from pressure_offset_sigma and water_density (call after
/// checkParameters() passed).
void finalise(LocalisationParams* p);

}  // namespace tagloc
