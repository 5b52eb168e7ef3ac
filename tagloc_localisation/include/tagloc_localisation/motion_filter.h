/**
 * @file motion_filter.h
 * @brief The vehicle's motion between images (ROS-free): a constant-velocity Kalman filter on the per-image poses, so
 * that what one image measures badly (a single far tag seen face-on leaves the camera free to swing around it by
 * degrees and centimetres) is filled in by the images before it, while what the image measures well stays the
 * image's.
 *
 * State: the pose T_world_base and its twist (velocity of base in world, world axes, m/s; angular velocity about the
 * world's fixed axes, rad/s). Errors in the covariance convention of fused_pose.h: [dp, dtheta] with p_true = p_est +
 * dp, R_true = Exp(dtheta) R_est, then [dv, domega]. Between images the twist is held and white accelerations of
 * spectral density `acceleration_noise` (m/s^2/sqrt(Hz)) and `angular_acceleration_noise` (rad/s^2/sqrt(Hz)) make
 * the uncertainty grow; each image's pose with its covariance is one measurement of the pose.
 *
 * An image whose pose the prediction does not explain (chi-square of the innovation over 6 degrees of freedom above
 * `gate_chi2`), or whose own covariance rejects the filtered pose (its chi-square against the image's pose and
 * covariance above `gate_chi2`), restarts the filter at that image's pose: the image decides, the past never
 * overrules it. So do an image more than `max_gap` after the last one and time going back.
 */
#pragma once

#include <Eigen/Core>
#include <Eigen/Geometry>

#include "tagloc_localisation/se3.h"

namespace tagloc
{
using Matrix12d = Eigen::Matrix<double, 12, 12>;

struct MotionFilterParams
{
  double acceleration_noise = 1.0;              ///< m/s^2/sqrt(Hz): white acceleration of the vehicle
  double angular_acceleration_noise = 1.0;      ///< rad/s^2/sqrt(Hz)
  double initial_velocity_sigma = 1.0;          ///< m/s, per axis, at a (re)start
  double initial_angular_velocity_sigma = 1.0;  ///< rad/s, per axis, at a (re)start
  double gate_chi2 = 22.5;  ///< chi-square (6 dof; 99.9 %) of the innovation, or of the result against the image,
                            ///< above which the image restarts it
  double max_gap = 1.0;     ///< s between images above which it restarts
};

/// What one image did to the filter.
enum class MotionUpdate
{
  kStarted,    ///< first image, or after reset()
  kUpdated,    ///< the image's pose fused with the prediction
  kRestarted,  ///< the image contradicted the prediction (gate), came after max_gap, or time went back
};

class MotionFilter
{
public:
  explicit MotionFilter(const MotionFilterParams& params = {}) : params_(params) {}

  const MotionFilterParams& params() const
  {
    return params_;
  }

  /**
   * @brief One image's pose (base in world) with its covariance (fused_pose.h convention) at `stamp` (s).
   * @return what it did; afterwards pose() / covariance() are the filter's estimate at `stamp`.
   */
  MotionUpdate update(double stamp, const Eigen::Isometry3d& T_world_base, const Matrix6d& covariance);

  /// Forget the motion (e.g. a new map).
  void reset()
  {
    started_ = false;
  }

  bool started() const
  {
    return started_;
  }

  /// The estimate after the last update.
  const Eigen::Isometry3d& pose() const
  {
    return T_world_base_;
  }
  Matrix6d covariance() const
  {
    return P_.topLeftCorner<6, 6>();
  }
  /// [v, omega]: world axes, m/s and rad/s.
  const Vector6d& twist() const
  {
    return twist_;
  }
  /// Chi-square of the last image's innovation (6 dof); -1 at a (re)start by time.
  double lastChi2() const
  {
    return last_chi2_;
  }

private:
  /// (Re)starts at an image's pose (velocity 0, initial sigmas), records `chi2` as lastChi2() and returns `why`.
  MotionUpdate start(double stamp, const Eigen::Isometry3d& T_world_base, const Matrix6d& covariance, MotionUpdate why,
                     double chi2);

  MotionFilterParams params_;
  bool started_ = false;
  double stamp_ = 0.0;
  Eigen::Isometry3d T_world_base_ = Eigen::Isometry3d::Identity();
  Vector6d twist_ = Vector6d::Zero();
  Matrix12d P_ = Matrix12d::Zero();
  double last_chi2_ = -1.0;
};

}  // namespace tagloc
