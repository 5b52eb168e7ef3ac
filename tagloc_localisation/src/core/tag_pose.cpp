#include "tagloc_localisation/tag_pose.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <opencv2/calib3d.hpp>
#include <opencv2/core/eigen.hpp>

#include <Eigen/Cholesky>

#include "tagloc_localisation/text.h"

namespace tagloc
{
namespace
{
Eigen::Isometry3d fromRvecTvec(const cv::Mat& rvec, const cv::Mat& tvec)
{
  cv::Matx33d R;
  cv::Rodrigues(rvec, R);
  Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
  for (int r = 0; r < 3; ++r)
  {
    for (int c = 0; c < 3; ++c)
    {
      T.linear()(r, c) = R(r, c);
    }
    T.translation()(r) = tvec.at<double>(r);
  }
  return T;
}

constexpr int kMaxRefineIterations = 20;  // refinePlanarPose(): Gauss-Newton steps (2-4 from IPPE's solutions)
constexpr double kRefineSettled = 1e-12;  // refinePlanarPose(): stop when no step component (m, rad) is above this

/**
 * T_cam_tag refined to the least squares of the corners' normalised undistorted coordinates (the objective and the
 * start of OpenCV's solvePnPRefineLM, which this replaces: through OpenCV's generic matrices each of its iterations
 * cost 20-30 us, and two calls were most of a tag's pose). Levenberg-Marquardt with tagCornerJacobian on a unit
 * camera: Gauss-Newton steps while they lower the cost (2-4 from IPPE's solutions), damped (Marquardt's scaling) when
 * one does not, until no step component moves by kRefineSettled (m, rad) or no damped step lowers the cost. False
 * (T unchanged) when a corner is not in front of the camera.
 */
bool refinePlanarPose(const std::array<Eigen::Vector2d, 4>& normalised, double size, Eigen::Isometry3d* T)
{
  static const CameraModel unit = CameraModel::pinhole(1, 1, 1.0, 1.0, 0.0, 0.0);
  const auto corners = tagCornersInTagFrame(size);
  const auto residuals = [&](const Eigen::Isometry3d& pose, Eigen::Matrix<double, 8, 1>* r)
  {
    for (int k = 0; k < 4; ++k)
    {
      const Eigen::Vector3d p = pose * corners[k];
      if (!(p.z() > 1e-9))
      {
        return false;
      }
      r->segment<2>(2 * k) = normalised[k] - p.head<2>() / p.z();
    }
    return r->allFinite();
  };
  Eigen::Isometry3d pose = *T;
  Eigen::Matrix<double, 8, 1> r;
  if (!residuals(pose, &r))
  {
    return false;
  }
  double cost = r.squaredNorm(), lambda = 0.0;
  for (int iteration = 0; iteration < kMaxRefineIterations; ++iteration)
  {
    const auto J = tagCornerJacobian(pose, size, unit, nullptr);
    if (!J)
    {
      break;
    }
    const Matrix6d H = J->transpose() * *J;
    const Vector6d g = J->transpose() * r;
    bool lowered = false;
    Vector6d step = Vector6d::Zero();
    for (int attempt = 0; attempt < 12 && !lowered; ++attempt)
    {
      Matrix6d A = H;
      A.diagonal() *= 1.0 + lambda;
      step = A.ldlt().solve(g);
      Eigen::Matrix<double, 8, 1> r_next;
      const Eigen::Isometry3d next = pose * fromVector(step);
      if (step.allFinite() && residuals(next, &r_next) && r_next.squaredNorm() <= cost)
      {
        pose = next;
        r = r_next;
        cost = r_next.squaredNorm();
        lowered = true;
        lambda = lambda > 1e-6 ? 0.1 * lambda : 0.0;
      }
      else
      {
        lambda = lambda > 0.0 ? 10.0 * lambda : 1e-4;
      }
    }
    if (!lowered || step.cwiseAbs().maxCoeff() < kRefineSettled)
    {
      break;
    }
  }
  *T = pose;
  return true;
}
}  // namespace

std::optional<Eigen::Matrix<double, 8, 6>> tagCornerJacobian(const Eigen::Isometry3d& T_cam_tag, double size,
                                                             const CameraModel& camera,
                                                             const std::array<Eigen::Vector2d, 4>* linearise_at)
{
  const auto corners = tagCornersInTagFrame(size);
  const Eigen::Matrix3d& R = T_cam_tag.linear();
  Eigen::Matrix<double, 8, 6> J;
  for (int k = 0; k < 4; ++k)
  {
    const Eigen::Vector3d p = T_cam_tag * corners[k];
    if (!(p.z() > 1e-9))
    {
      return std::nullopt;
    }
    const Eigen::Vector2d n =
        linearise_at ? camera.undistortToNormalised((*linearise_at)[k]) : Eigen::Vector2d(p.x() / p.z(), p.y() / p.z());
    if (!n.allFinite())
    {
      return std::nullopt;
    }
    Eigen::Matrix<double, 2, 3> dn_dp;  // d(x/z, y/z) / dp
    dn_dp << 1.0 / p.z(), 0.0, -p.x() / (p.z() * p.z()), 0.0, 1.0 / p.z(), -p.y() / (p.z() * p.z());
    Eigen::Matrix<double, 3, 6> dp_dd;  // p = R (Exp(w) c + v) + t: dp/dv = R, dp/dw = -R skew(c)
    dp_dd << R, -R * skew(corners[k]);
    J.block<2, 6>(2 * k, 0) = camera.distortionJacobian(n) * dn_dp * dp_dd;
  }
  if (!J.allFinite())
  {
    return std::nullopt;
  }
  return J;
}

std::optional<Matrix6d> tagPoseInformation(const Eigen::Isometry3d& T_cam_tag, double size, const CameraModel& camera,
                                           const std::array<Eigen::Matrix2d, 4>& corner_covariances,
                                           const std::array<Eigen::Vector2d, 4>* linearise_at)
{
  const auto J = tagCornerJacobian(T_cam_tag, size, camera, linearise_at);
  if (!J)
  {
    return std::nullopt;
  }
  Matrix6d information = Matrix6d::Zero();
  for (int k = 0; k < 4; ++k)
  {
    const Eigen::LLT<Eigen::Matrix2d> llt(corner_covariances[k]);
    if (!corner_covariances[k].allFinite() || llt.info() != Eigen::Success)
    {
      return std::nullopt;
    }
    const Eigen::Matrix<double, 2, 6> Jw = llt.matrixL().solve(J->block<2, 6>(2 * k, 0));  // whitened
    information += Jw.transpose() * Jw;
  }
  return information;
}

std::optional<double> impliedPoseNees(const Eigen::Isometry3d& T_cam_tag, double size, const CameraModel& camera,
                                      const std::array<Eigen::Matrix2d, 4>& corner_covariances,
                                      const std::array<Eigen::Vector2d, 4>& corner_errors)
{
  const auto J = tagCornerJacobian(T_cam_tag, size, camera);
  const auto information = tagPoseInformation(T_cam_tag, size, camera, corner_covariances);
  if (!J || !information)
  {
    return std::nullopt;
  }
  Eigen::Matrix<double, 6, 1> g = Eigen::Matrix<double, 6, 1>::Zero();
  for (int k = 0; k < 4; ++k)
  {
    g += J->block<2, 6>(2 * k, 0).transpose() * corner_covariances[k].ldlt().solve(corner_errors[k]);
  }
  return g.dot(information->ldlt().solve(g));
}

double borderDistance(const std::array<Eigen::Vector2d, 4>& corners, const CameraModel& camera)
{
  double m = std::numeric_limits<double>::infinity();
  for (const Eigen::Vector2d& c : corners)
  {
    if (!c.allFinite())
    {
      return std::numeric_limits<double>::quiet_NaN();
    }
    m = std::min({m, c.x(), c.y(), camera.width() - 1.0 - c.x(), camera.height() - 1.0 - c.y()});
  }
  return m;
}

std::string describeGate(GateResult result, const QualityGates& gates)
{
  switch (result)
  {
    case GateResult::kPass:
      return "passed";
    case GateResult::kHamming:
      return "hamming > " + std::to_string(gates.max_hamming);
    case GateResult::kDecisionMargin:
      return "decision margin < " + text::fixed(gates.min_decision_margin, 1);
    case GateResult::kReprojectionError:
      return "reprojection error > " + text::fixed(gates.max_reprojection_error, 2) + " px";
    case GateResult::kAmbiguity:
      return "ambiguity ratio > " + text::fixed(gates.max_ambiguity_ratio, 2);
    case GateResult::kViewingAngle:
      return "viewing angle > " + text::fixed(gates.max_viewing_angle * text::kRadToDeg, 1) + " deg";
    case GateResult::kDistance:
      return "distance outside [" + text::fixed(gates.min_distance, 2) + ", " + text::fixed(gates.max_distance, 2) +
             "] m";
    case GateResult::kOutsideImage:
      return "tag not fully inside the image (" + text::fixed(gates.image_border, 1) + " px border)";
  }
  return "unknown";
}

GateResult checkGates(const TagObservation& obs, const CameraModel& camera, const QualityGates& gates)
{
  constexpr double kInf = std::numeric_limits<double>::infinity();
  const auto above = [](double v, double max) { return max < kInf && !(v <= max); };
  const auto below = [](double v, double min) { return min > -kInf && !(v >= min); };
  if (obs.detection.hamming > gates.max_hamming)
  {
    return GateResult::kHamming;
  }
  if (obs.detection.decision_margin < gates.min_decision_margin)
  {
    return GateResult::kDecisionMargin;
  }
  if (below(borderDistance(obs.detection.corners, camera), gates.image_border))
  {
    return GateResult::kOutsideImage;
  }
  if (above(obs.viewing_angle, gates.max_viewing_angle))
  {
    return GateResult::kViewingAngle;
  }
  if (below(obs.distance, gates.min_distance) || above(obs.distance, gates.max_distance))
  {
    return GateResult::kDistance;
  }
  if (above(obs.reprojection_error, gates.max_reprojection_error))
  {
    return GateResult::kReprojectionError;
  }
  if (above(obs.ambiguity_ratio, gates.max_ambiguity_ratio))
  {
    return GateResult::kAmbiguity;
  }
  return GateResult::kPass;
}

double reprojectionError(const Eigen::Isometry3d& T_cam_tag, double size, const CameraModel& camera,
                         const std::array<Eigen::Vector2d, 4>& pixels)
{
  const auto corners = tagCornersInTagFrame(size);
  double sum = 0.0;
  for (int k = 0; k < 4; ++k)
  {
    const Eigen::Vector3d p = T_cam_tag * corners[k];
    if (p.z() <= 0.0)
    {
      return std::numeric_limits<double>::infinity();
    }
    sum += (camera.project(p) - pixels[k]).squaredNorm();
  }
  return std::sqrt(sum / 4.0);
}

double viewingAngle(const Eigen::Isometry3d& T_cam_tag)
{
  const Eigen::Vector3d normal = T_cam_tag.linear().col(2);    // tag +z in the camera frame
  const Eigen::Vector3d to_camera = -T_cam_tag.translation();  // tag centre -> camera origin
  const double n = to_camera.norm();
  if (n <= 0.0)
  {
    return 0.0;
  }
  return std::acos(std::max(-1.0, std::min(1.0, normal.dot(to_camera) / n)));
}

std::optional<TagObservation> estimateTagPose(const Detection& detection, double size, const CameraModel& camera)
{
  if (!(size > 0.0))
  {
    return std::nullopt;
  }
  TagObservation obs;
  obs.detection = detection;
  obs.size = size;
  for (int k = 0; k < 4; ++k)
  {
    obs.normalised[k] = camera.undistortToNormalised(detection.corners[k]);
    if (!obs.normalised[k].allFinite())
    {
      return std::nullopt;
    }
  }
  // IPPE_SQUARE wants the object points (-h, h), (h, h), (h, -h), (-h, -h): our corners 3, 2, 1, 0.
  const double h = 0.5 * size;
  const std::vector<cv::Point3d> object{{-h, h, 0}, {h, h, 0}, {h, -h, 0}, {-h, -h, 0}};
  std::vector<cv::Point2d> image;
  for (int k : {3, 2, 1, 0})
  {
    image.emplace_back(obs.normalised[k].x(), obs.normalised[k].y());
  }
  // Degenerate quads (collinear corners) give no meaningful pose.
  const cv::Point2d d1 = image[2] - image[0], d2 = image[3] - image[1];
  if (std::abs(d1.x * d2.y - d1.y * d2.x) < 1e-12)
  {
    return std::nullopt;
  }
  const cv::Matx33d K = cv::Matx33d::eye();
  std::vector<cv::Mat> rvecs, tvecs;
  int n = 0;
  try
  {
    n = cv::solvePnPGeneric(object, image, K, cv::noArray(), rvecs, tvecs, false, cv::SOLVEPNP_IPPE_SQUARE);
  }
  catch (const cv::Exception&)
  {
    return std::nullopt;
  }
  struct Candidate
  {
    Eigen::Isometry3d T;
    double err;
  };
  std::vector<Candidate> candidates;
  for (int i = 0; i < n; ++i)
  {
    cv::Mat rvec, tvec;
    rvecs[i].convertTo(rvec, CV_64F);
    tvecs[i].convertTo(tvec, CV_64F);
    Eigen::Isometry3d T = fromRvecTvec(rvec, tvec);
    if (!T.matrix().allFinite())
    {
      continue;
    }
    refinePlanarPose(obs.normalised, size, &T);  // when it cannot: the unrefined IPPE solution
    if (!(T.translation().z() > 0.0) || !T.matrix().allFinite())
    {
      continue;
    }
    const double err = reprojectionError(T, size, camera, detection.corners);
    if (!std::isfinite(err))  // a corner behind the camera (or not projectable): the tag is not in front of it
    {
      continue;
    }
    candidates.push_back({T, err});
  }
  if (candidates.empty())
  {
    return std::nullopt;
  }
  std::sort(candidates.begin(), candidates.end(), [](const Candidate& a, const Candidate& b) { return a.err < b.err; });
  obs.T_cam_tag = candidates[0].T;
  obs.reprojection_error = candidates[0].err;
  if (candidates.size() > 1)
  {
    obs.T_cam_tag_alt = candidates[1].T;
    obs.reprojection_error_alt = candidates[1].err;
    obs.ambiguity_ratio = obs.reprojection_error_alt > 0.0 ? obs.reprojection_error / obs.reprojection_error_alt : 1.0;
  }
  else
  {
    obs.T_cam_tag_alt = obs.T_cam_tag;
    obs.reprojection_error_alt = std::numeric_limits<double>::infinity();
    obs.ambiguity_ratio = 0.0;  // the other solution is behind the camera: no ambiguity
  }
  obs.distance = obs.T_cam_tag.translation().norm();
  obs.viewing_angle = viewingAngle(obs.T_cam_tag);
  return obs;
}

}  // namespace tagloc
