#include "tagloc_localisation/motion_filter.h"

#include <Eigen/Cholesky>
#include <cmath>

#include "tagloc_localisation/fused_pose.h"

namespace tagloc
{
MotionUpdate MotionFilter::start(double stamp, const Eigen::Isometry3d& T_world_base, const Matrix6d& covariance,
                                 MotionUpdate why, double chi2)
{
  started_ = true;
  last_chi2_ = chi2;
  stamp_ = stamp;
  T_world_base_ = T_world_base;
  twist_.setZero();
  P_.setZero();
  P_.topLeftCorner<6, 6>() = covariance;
  const double sv = params_.initial_velocity_sigma, sw = params_.initial_angular_velocity_sigma;
  P_.block<3, 3>(6, 6) = sv * sv * Eigen::Matrix3d::Identity();
  P_.block<3, 3>(9, 9) = sw * sw * Eigen::Matrix3d::Identity();
  return why;
}

MotionUpdate MotionFilter::update(double stamp, const Eigen::Isometry3d& T_world_base, const Matrix6d& covariance)
{
  const double dt = stamp - stamp_;
  if (!started_)
  {
    return start(stamp, T_world_base, covariance, MotionUpdate::kStarted, -1.0);
  }
  if (!(dt > 0.0) || dt > params_.max_gap)
  {
    return start(stamp, T_world_base, covariance, MotionUpdate::kRestarted, -1.0);
  }
  // Prediction: the twist held over dt; the errors [dp, dtheta, dv, domega] carried along (the rotation error
  // turned with the rotation, the twist's errors integrated), white accelerations added.
  const Eigen::Matrix3d R_step = expRotation(twist_.tail<3>() * dt);
  Eigen::Isometry3d T_pred = Eigen::Isometry3d::Identity();
  T_pred.linear() = R_step * T_world_base_.linear();
  T_pred.translation() = T_world_base_.translation() + twist_.head<3>() * dt;
  Matrix12d F = Matrix12d::Identity();
  F.block<3, 3>(0, 6) = dt * Eigen::Matrix3d::Identity();
  F.block<3, 3>(3, 3) = R_step;
  F.block<3, 3>(3, 9) = dt * Eigen::Matrix3d::Identity();
  Matrix12d Q = Matrix12d::Zero();
  const double qa = params_.acceleration_noise * params_.acceleration_noise;
  const double qw = params_.angular_acceleration_noise * params_.angular_acceleration_noise;
  const Eigen::Matrix3d I = Eigen::Matrix3d::Identity();
  for (const auto& [row, q] : {std::pair<int, double>{0, qa}, std::pair<int, double>{3, qw}})
  {
    Q.block<3, 3>(row, row) = q * dt * dt * dt / 3.0 * I;
    Q.block<3, 3>(row, row + 6) = q * dt * dt / 2.0 * I;
    Q.block<3, 3>(row + 6, row) = q * dt * dt / 2.0 * I;
    Q.block<3, 3>(row + 6, row + 6) = q * dt * I;
  }
  const Matrix12d P = F * P_ * F.transpose() + Q;

  // The image's pose measures the pose block.
  const Vector6d r = poseError(T_world_base, T_pred);
  const Matrix6d S = P.topLeftCorner<6, 6>() + covariance;
  const Eigen::LDLT<Matrix6d> ldlt(S);
  const double chi2 = r.dot(ldlt.solve(r));
  if (ldlt.info() != Eigen::Success || !std::isfinite(chi2) || chi2 > params_.gate_chi2)
  {
    return start(stamp, T_world_base, covariance, MotionUpdate::kRestarted, std::isfinite(chi2) ? chi2 : -1.0);
  }
  const Eigen::Matrix<double, 12, 6> K = P.leftCols<6>() * ldlt.solve(Matrix6d::Identity());
  const Eigen::Matrix<double, 12, 1> dx = K * r;
  Eigen::Isometry3d T_post = Eigen::Isometry3d::Identity();
  T_post.linear() = expRotation(dx.segment<3>(3)) * T_pred.linear();
  T_post.translation() = T_pred.translation() + dx.head<3>();
  // The image decides: a result that this image's own uncertainty rejects (the prediction pulled it along a
  // direction the image measures well) is not kept; the filter starts again at the image's pose.
  if (nees(poseError(T_world_base, T_post), covariance) > params_.gate_chi2)
  {
    return start(stamp, T_world_base, covariance, MotionUpdate::kRestarted, chi2);
  }
  T_world_base_ = T_post;
  twist_ += dx.tail<6>();
  Matrix12d A = Matrix12d::Identity();
  A.leftCols<6>() -= K;
  P_ = A * P * A.transpose() + K * covariance * K.transpose();
  P_ = 0.5 * (P_ + P_.transpose()).eval();
  stamp_ = stamp;
  last_chi2_ = chi2;
  return MotionUpdate::kUpdated;
}

}  // namespace tagloc
