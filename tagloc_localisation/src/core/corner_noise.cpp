#include "tagloc_localisation/corner_noise.h"

#include <algorithm>
#include <cmath>

#include "tagloc_localisation/tag_pose.h"

namespace tagloc
{
double quadSizePx(const std::array<Eigen::Vector2d, 4>& corners)
{
  double area = 0.0;
  for (int k = 0; k < 4; ++k)
  {
    const Eigen::Vector2d& a = corners[k];
    const Eigen::Vector2d& b = corners[(k + 1) % 4];
    area += a.x() * b.y() - a.y() * b.x();
  }
  return std::sqrt(std::abs(0.5 * area));
}

double CornerNoiseModel::biasSigma(double size_px, double viewing_angle) const
{
  const CornerNoiseParams& p = params_;
  constexpr double kMaxAngle = 75.0 * 3.14159265358979323846 / 180.0;
  const double t = std::tan(std::clamp(viewing_angle, 0.0, kMaxAngle));
  const double small = p.small_tag_px * 50.0 / std::max(size_px, 1.0);
  const double oblique = p.oblique_px * t * t * 50.0 / std::max(size_px, 1.0);
  return std::sqrt(p.floor_px * p.floor_px + small * small + oblique * oblique);
}

CornerCovariances CornerNoiseModel::cornerCovariances(const Detection& detection,
                                                      const TagObservation* observation) const
{
  CornerCovariances out;
  const CornerNoiseParams& p = params_;
  if (p.fixed_sigma_px > 0.0)
  {
    out.fill(p.fixed_sigma_px * p.fixed_sigma_px * Eigen::Matrix2d::Identity());
    return out;
  }
  if (!detection.refined)
  {
    out.fill(p.unrefined_sigma_px * p.unrefined_sigma_px * Eigen::Matrix2d::Identity());
    return out;
  }
  const double b = biasSigma(quadSizePx(detection.corners), observation ? observation->viewing_angle : 0.0);
  for (int k = 0; k < 4; ++k)
  {
    Eigen::Matrix2d F = detection.fit_covariance[k];
    if (!F.allFinite())
    {
      F.setZero();
    }
    out[k] = p.fit_scale * p.fit_scale * F + b * b * Eigen::Matrix2d::Identity();
  }
  return out;
}

}  // namespace tagloc
