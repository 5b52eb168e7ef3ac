/**
 * @file registration_params.h
 * @brief Every parameter of the registration nodelet (ROS-free): one struct whose member initialisers are the
 * defaults (config/registration.yaml and the package README list the same values, which a test checks), the one list
 * of parameter names (visitParameters), their validation and the values derived from them.
 *
 * Units: metres, seconds (ROS time unless said otherwise), radians, pixels.
 */
#pragma once

#include <string>
#include <vector>

#include "tagloc_localisation/detector.h"
#include "tagloc_localisation/parameter_error.h"
#include "tagloc_registration/pair_collector.h"
#include "tagloc_registration/pair_estimator.h"
#include "tagloc_registration/registrar.h"

namespace tagloc
{
struct RegistrationParams
{
  std::string tag_family = "tag36h11";
  double tag_size = 0.224;  ///< metres, outer edge of the black border, every tag
  int reference_tag = 0;
  std::string world_frame = "map";
  std::string camera_frame = "camera_optical_frame";  ///< expected image frame_id, only checked; "" = no check
  std::string map_path;                               ///< save_map with an empty path (the wrapper fills the default)
  int min_frames = 15;                                ///< frames per call when the request says 0
  double timeout = 5.0;                               ///< seconds of ROS time per call when the request says 0
  double clock_stall_timeout = 10.0;                  ///< seconds of wall time with ROS time standing still
  int queue_size = 5;                                 ///< image subscriber queue
  double preview_rate = 5.0;                          ///< Hz (wall time) of ~detections between calls, 0 = off
  // The vehicle's IMU and pressure sensor (gravity and the reference tag's depth in the map).
  std::string base_frame = "base_link";  ///< the pressure sensor sits at its origin (tf camera <- base_frame)
  std::string imu_topic;                 ///< sensor_msgs/Imu; "" = not used
  std::string pressure_topic;            ///< sensor_msgs/FluidPressure; "" = not used
  double water_density = 1025.0;         ///< kg/m^3
  double surface_pressure = 101325.0;    ///< Pa, at the water surface (the atmosphere)
  double imu_attitude_sigma = 0.0035;    ///< rad, white attitude noise of the IMU per axis (0.2 deg)
  double pressure_sigma = 150.0;         ///< Pa, pressure noise (1.5 cm of sea water)
  double imu_max_gap = 0.1;              ///< s, longest gap between IMU messages interpolated across
  double pressure_max_gap = 0.5;         ///< s, same for the pressure messages
  QualityGates gates;
  RegistrarParams registrar;  ///< family, world frame, reference tag and size are copied in by finalise()
  DetectorParams detector;    ///< family and max_hamming are copied in by finalise()
};

/**
 * @brief Calls visit(name, member) for every parameter read from the private namespace, in the order of
 * config/registration.yaml. The one list of parameter names: the wrapper reads them with it, the tests compare the
 * defaults with the YAML file and the README with it. (map_path is read separately: its default depends on $HOME.)
 */
template <class Visitor>
void visitParameters(RegistrationParams& p, Visitor&& visit)
{
  visit("tag_family", p.tag_family);
  visit("tag_size", p.tag_size);
  visit("reference_tag", p.reference_tag);
  visit("world_frame", p.world_frame);
  visit("camera_frame", p.camera_frame);
  visit("base_frame", p.base_frame);
  visit("min_frames", p.min_frames);
  visit("timeout", p.timeout);
  visit("clock_stall_timeout", p.clock_stall_timeout);
  visit("queue_size", p.queue_size);
  visit("preview_rate", p.preview_rate);
  visit("max_hamming", p.gates.max_hamming);
  visit("min_decision_margin", p.gates.min_decision_margin);
  visit("max_reprojection_error", p.gates.max_reprojection_error);
  visit("max_ambiguity_ratio", p.gates.max_ambiguity_ratio);
  visit("max_viewing_angle", p.gates.max_viewing_angle);
  visit("min_distance", p.gates.min_distance);
  visit("max_distance", p.gates.max_distance);
  visit("image_border", p.gates.image_border);
  visit("max_translation_std", p.registrar.estimator.max_translation_std);
  visit("max_rotation_std", p.registrar.estimator.max_rotation_std);
  visit("outlier_mad_k", p.registrar.estimator.outlier_mad_k);
  visit("min_inlier_fraction", p.registrar.estimator.min_inlier_fraction);
  visit("corner_sigma", p.registrar.estimator.corner_sigma);
  visit("repeat_max_mahalanobis", p.registrar.repeat_max_mahalanobis);
  visit("pose_graph", p.registrar.use_pose_graph);
  visit("imu_topic", p.imu_topic);
  visit("pressure_topic", p.pressure_topic);
  visit("water_density", p.water_density);
  visit("surface_pressure", p.surface_pressure);
  visit("imu_attitude_sigma", p.imu_attitude_sigma);
  visit("imu_attitude_bias_sigma", p.registrar.gravity.bias_sigma);
  visit("imu_correlation_time", p.registrar.gravity.correlation_time);
  visit("imu_max_gap", p.imu_max_gap);
  visit("pressure_sigma", p.pressure_sigma);
  visit("pressure_max_gap", p.pressure_max_gap);
  visit("quad_decimate", p.detector.quad_decimate);
  visit("quad_sigma", p.detector.quad_sigma);
  visit("refine_edges", p.detector.refine_edges);
  visit("refine_corners", p.detector.refine_corners);
  visit("decode_sharpening", p.detector.decode_sharpening);
  visit("nthreads", p.detector.nthreads);
}

/// Every out-of-range parameter (empty: all valid). The detector's own checks (Detector::create) come on top.
std::vector<ParameterError> checkParameters(const RegistrationParams& p);

/**
 * @brief Copies the shared values into the nested structs: the family, world frame, reference tag and tag size into
 * registrar, family and max_hamming into detector, and caps the estimator's min_inliers at min_frames (a call may
 * ask for fewer frames than min_inliers; all of them must agree then).
 */
void finalise(RegistrationParams* p);

}  // namespace tagloc
