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

double CornerNoiseModel::biasSigma(double size_px, double viewing_angle, double edge_width,
                                   double contrast_to_noise) const
{
  const CornerNoiseParams& p = params_;
  constexpr double kMaxAngle = 75.0 * 3.14159265358979323846 / 180.0;
  const double t = std::tan(std::clamp(viewing_angle, 0.0, kMaxAngle));
  const double small = p.small_tag_px * 50.0 / std::max(size_px, 1.0);
  const double oblique = p.oblique_px * t * t * 50.0 / std::max(size_px, 1.0);
  const double blurred = blurSigma(size_px, edge_width);
  const double low_contrast = contrast_to_noise > 0.0 && std::isfinite(contrast_to_noise)
                                  ? p.low_contrast_px * 50.0 / (std::max(size_px, 1.0) * contrast_to_noise)
                                  : 0.0;
  return std::sqrt(p.floor_px * p.floor_px + small * small + oblique * oblique + blurred * blurred +
                   low_contrast * low_contrast);
}

double CornerNoiseModel::blurSigma(double size_px, double edge_width) const
{
  const CornerNoiseParams& p = params_;
  const double excess = std::isfinite(edge_width) ? std::max(0.0, edge_width - p.blur_width0_px) : 0.0;
  return p.blur_px * excess * excess * excess * std::pow(50.0 / std::max(size_px, 1.0), 2);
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
  const double size_px = quadSizePx(detection.corners);
  if (!detection.refined)
  {
    // libapriltag's corners; the blur the refinement measured before it gave up (wider than its reach) adds on
    for (int k = 0; k < 4; ++k)
    {
      const double b = blurSigma(size_px, detection.edge_width[k]);
      out[k] = (p.unrefined_sigma_px * p.unrefined_sigma_px + b * b) * Eigen::Matrix2d::Identity();
    }
    return out;
  }
  const double angle = observation ? observation->viewing_angle : 0.0;
  for (int k = 0; k < 4; ++k)
  {
    const double b = biasSigma(size_px, angle, detection.edge_width[k], detection.contrast_to_noise[k]);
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
