/**
 * @file gravity_estimator.h
 * @brief Gravity ("down") and the reference tag's depth in the world frame from the vehicle's IMU and pressure sensor
 * during registration (ROS-free).
 *
 * Every image the registration uses gives, per tag i in it, one record: gravity measured in the camera frame
 * (d_cam, the IMU's down through the camera <- IMU mount) and the tag's pose T_cam_i in that image, optionally the
 * camera's depth. Once the tags' world poses T_world_i are known, each record gives down in the world frame,
 * v = R_world_i * R_cam_i^T * d_cam, and the camera's position t_world_cam of T_world_cam = T_world_i * inv(T_cam_i);
 * the records are combined into a weighted mean on the sphere and the depth of the world origin,
 * depth_cam - down_world . t_world_cam.
 *
 * Uncertainty: each record's direction error is the IMU's attitude noise plus the single-image tag pose's rotation
 * error (its Cramer-Rao bound). The IMU's attitude error is time-correlated (an AHRS filters it), so records within
 * one `correlation_time` are counted as one independent sample, the spread of the records about the mean inflates
 * the result when it is larger than their sigmas say, and a constant attitude bias (`bias_sigma`: the AHRS's tilt
 * error and the IMU mount's misalignment, which no averaging removes) is added; so is the uncertainty of the tags'
 * world poses (the map's own error, common to all records of a tag). Angles in radians, lengths in metres, times in
 * seconds.
 */
#pragma once

#include <Eigen/Geometry>
#include <map>
#include <optional>
#include <string>
#include <vector>

#include "tagloc_localisation/attitude.h"

namespace tagloc
{
/// The vehicle's sensors at one image, in the camera frame.
struct FrameAiding
{
  std::optional<GravityMeasurement> gravity;  ///< down in the camera frame (unit) and its sigma (rad)
  std::optional<double> depth;                ///< depth of the camera's origin below the surface, metres
  double depth_sigma = 0.0;                   ///< metres
};

/**
 * @brief Depth of the camera's origin from the depth of the pressure sensor at the base frame's origin:
 * base_depth + down . (camera origin - base origin) = base_depth - down_cam . t_cam_base.
 * @param down_cam unit down in the camera frame
 * @param T_cam_base pose of the base frame in the camera frame (inverse of the camera mount)
 */
double cameraDepth(double base_depth, const Eigen::Vector3d& down_cam, const Eigen::Isometry3d& T_cam_base);

/**
 * @brief Checks a gravity measurement: down finite with a norm within 1e-2 of 1, sigma finite and in [0, 1) rad.
 * @return "" when it is usable, else what is wrong.
 */
std::string checkGravityMeasurement(const GravityMeasurement& m);

struct GravityEstimatorParams
{
  double bias_sigma = 0.0017;     ///< rad, constant attitude error of the IMU and its mount (1 sigma per axis)
  double correlation_time = 1.0;  ///< s, records closer in time than this count as one independent sample
  double gate = 5.0;              ///< a record further than this many of its sigmas from the mean is rejected
  double min_sigma = 1e-4;        ///< rad, floor of a record's direction sigma
};

/// One tag in one image with the sensors of that image.
struct GravityRecord
{
  double stamp = 0.0;  ///< image stamp, s
  int tag = -1;
  Eigen::Isometry3d T_cam_tag = Eigen::Isometry3d::Identity();  ///< the tag's pose in that image (planar solution used)
  /// Covariance of T_cam_tag's rotation (right perturbation, in the tag frame), rad^2; zero = not known.
  Eigen::Matrix3d rotation_covariance = Eigen::Matrix3d::Zero();
  FrameAiding aiding;  ///< gravity required; depth optional
};

struct GravityEstimate
{
  bool ok = false;
  std::string error;                                     ///< why not ok
  Eigen::Vector3d down = -Eigen::Vector3d::UnitZ();      ///< unit, world frame
  double sigma = 0.0;                                    ///< rad, the larger axis of the 2x2 covariance
  Eigen::Matrix2d covariance = Eigen::Matrix2d::Zero();  ///< rad^2, about basis() of down
  double white_sigma = 0.0;                              ///< rad, the averaged (noise) part alone
  double map_sigma = 0.0;                                ///< rad, the tags' world poses' part alone
  unsigned records = 0;                                  ///< records used
  unsigned rejected = 0;                                 ///< records gated out
  unsigned refused = 0;                                  ///< records add() refused (not stored)
  unsigned frames = 0;                                   ///< distinct images among the records used
  unsigned independent = 0;                              ///< correlation_time bins among them
  double rms_residual = 0.0;                             ///< rad, RMS angle of the records used about the mean
  bool has_depth = false;
  double depth = 0.0;        ///< depth of the world origin below the surface, metres
  double depth_sigma = 0.0;  ///< metres
  unsigned depth_records = 0;
};

class GravityEstimator
{
public:
  explicit GravityEstimator(const GravityEstimatorParams& params = GravityEstimatorParams()) : params_(params) {}

  /**
   * @brief Adds a record. Refused (false, nothing stored, *why set) without gravity, with a gravity that fails
   * checkGravityMeasurement, a non-finite pose, covariance or stamp, or a depth or depth sigma that is not finite or
   * a negative depth sigma.
   */
  bool add(const GravityRecord& record, std::string* why = nullptr);

  /// Records stored.
  std::size_t size() const
  {
    return records_.size();
  }
  void clear()
  {
    records_.clear();
    refused_ = 0;
  }

  /**
   * @brief Combines the records of the tags that have a world pose.
   * @param T_world_tag poses of the tags in the world frame
   * @param world_rotation_covariance covariance of each tag's world rotation (right perturbation, tag frame, rad^2);
   * a tag without an entry (the reference) counts as exact
   * @return ok = false (error says why) without records of a tag in T_world_tag
   */
  GravityEstimate estimate(const std::map<int, Eigen::Isometry3d>& T_world_tag,
                           const std::map<int, Eigen::Matrix3d>& world_rotation_covariance = {}) const;

private:
  GravityEstimatorParams params_;
  std::vector<GravityRecord> records_;
  unsigned refused_ = 0;
};

}  // namespace tagloc
