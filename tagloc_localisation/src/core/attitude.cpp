#include "tagloc_localisation/attitude.h"

#include <algorithm>
#include <cmath>
#include <limits>

namespace tagloc
{
Eigen::Vector3d downInImu(const Eigen::Quaterniond& q_G_imu)
{
  return q_G_imu.normalized().conjugate() * -Eigen::Vector3d::UnitZ();
}

bool AttitudeBuffer::add(const AttitudeSample& sample)
{
  const double n = sample.q_G_imu.norm();
  if (!sample.q_G_imu.coeffs().allFinite() || n < 0.9 || n > 1.1)
  {
    return false;
  }
  return series_.add(sample.stamp, sample.q_G_imu.normalized());
}

std::optional<Eigen::Quaterniond> AttitudeBuffer::attitudeAt(double stamp) const
{
  return series_.at(stamp, [](const Eigen::Quaterniond& a, const Eigen::Quaterniond& b, double f)
                    { return Eigen::Quaterniond(a.slerp(f, b).normalized()); });
}

std::optional<Eigen::Vector3d> AttitudeBuffer::downAt(double stamp) const
{
  const auto q = attitudeAt(stamp);
  if (!q)
  {
    return std::nullopt;
  }
  return downInImu(*q);
}

namespace
{
double wrapAngle(double a)
{
  return std::atan2(std::sin(a), std::cos(a));
}
}  // namespace

Eigen::Matrix3d AttitudeAiding::worldFromG(const Eigen::Vector3d& down_world, double psi)
{
  const Eigen::Vector3d up = -down_world.normalized();
  const Eigen::Matrix3d A = Eigen::Quaterniond::FromTwoVectors(Eigen::Vector3d::UnitZ(), up).toRotationMatrix();
  return Eigen::AngleAxisd(psi, up).toRotationMatrix() * A;
}

double AttitudeAiding::offsetOf(const ImuAttitude& imu, const Eigen::Vector3d& down_world,
                                const Eigen::Matrix3d& R_world_cam)
{
  const Eigen::Vector3d up = -down_world.normalized();
  const Eigen::Matrix3d R_G_cam = imu.q_G_imu.normalized().toRotationMatrix() * imu.R_cam_imu.transpose();
  // R_world_G as the pose says, compared with psi = 0 on a horizontal direction
  const Eigen::Matrix3d M = R_world_cam * R_G_cam.transpose() * worldFromG(down_world, 0.0).transpose();
  const Eigen::Vector3d e = up.unitOrthogonal();
  Eigen::Vector3d f = M * e;
  f -= up * up.dot(f);
  return std::atan2(up.dot(e.cross(f)), e.dot(f));
}

double AttitudeAiding::headingSigma(double stamp) const
{
  if (!tied_)
  {
    return std::numeric_limits<double>::infinity();
  }
  const double dt = std::max(0.0, stamp - stamp_);
  return std::sqrt(var_ + params_.heading_random_walk * params_.heading_random_walk * dt);
}

std::optional<AttitudePrior> AttitudeAiding::prior(double stamp, const ImuAttitude& imu,
                                                   const Eigen::Vector3d& down_world, double map_sigma) const
{
  if (!imu.q_G_imu.coeffs().allFinite() || !imu.R_cam_imu.allFinite() || !down_world.allFinite() ||
      !(down_world.norm() > 0.5) || !std::isfinite(map_sigma) || !std::isfinite(stamp))
  {
    return std::nullopt;
  }
  AttitudePrior p;
  p.down_world = down_world.normalized();
  p.down_cam = (imu.R_cam_imu * downInImu(imu.q_G_imu)).normalized();
  p.tilt_sigma = std::sqrt(params_.tilt_sigma * params_.tilt_sigma + map_sigma * map_sigma);
  const double h = headingSigma(stamp);
  if (h <= params_.heading_max_sigma)
  {
    p.has_heading = true;
    p.heading_sigma = std::sqrt(h * h + params_.heading_noise * params_.heading_noise);
    p.R_world_cam =
        worldFromG(p.down_world, psi_) * imu.q_G_imu.normalized().toRotationMatrix() * imu.R_cam_imu.transpose();
  }
  return p;
}

void AttitudeAiding::update(double stamp, const ImuAttitude& imu, const Eigen::Vector3d& down_world,
                            const Eigen::Matrix3d& R_world_cam, const Eigen::Matrix3d& rotation_covariance,
                            bool heading_used)
{
  if (!std::isfinite(stamp) || !R_world_cam.allFinite() || !rotation_covariance.allFinite() ||
      !imu.q_G_imu.coeffs().allFinite() || !(down_world.norm() > 0.5))
  {
    return;
  }
  if (tied_ && stamp < stamp_)
  {
    reset();  // time went backwards
  }
  const Eigen::Vector3d up = -down_world.normalized();
  const double z = offsetOf(imu, down_world, R_world_cam);
  const double r = std::max(0.0, up.dot(rotation_covariance * up)) + params_.heading_noise * params_.heading_noise;
  if (heading_used && tied_)
  {
    // the pose fused this tie's heading with the corners: its heading is the filter's update
    psi_ = z;
    var_ = std::min(r, headingSigma(stamp) * headingSigma(stamp));
    stamp_ = stamp;
    rejections_ = 0;
    return;
  }
  if (!tied_)
  {
    if (r <= params_.heading_tie_sigma * params_.heading_tie_sigma)
    {
      tied_ = true;
      psi_ = z;
      var_ = r;
      stamp_ = stamp;
      rejections_ = 0;
    }
    return;
  }
  const double p = headingSigma(stamp) * headingSigma(stamp);
  const double nu = wrapAngle(z - psi_);
  if (nu * nu > params_.heading_gate_chi2 * (p + r))
  {
    if (++rejections_ >= params_.heading_max_rejections)
    {
      reset();
    }
    return;
  }
  const double k = p / (p + r);
  psi_ = wrapAngle(psi_ + k * nu);
  var_ = (1.0 - k) * p;
  stamp_ = stamp;
  rejections_ = 0;
}

bool ScalarBuffer::add(double stamp, double value)
{
  return std::isfinite(value) && series_.add(stamp, value);
}

std::optional<double> ScalarBuffer::valueAt(double stamp) const
{
  return series_.at(stamp, [](double a, double b, double f) { return a + f * (b - a); });
}

}  // namespace tagloc
