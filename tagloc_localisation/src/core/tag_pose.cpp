#include "tagloc_localisation/tag_pose.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <opencv2/calib3d.hpp>
#include <opencv2/core/eigen.hpp>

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
}  // namespace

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
    cv::Mat rvec = rvecs[i].clone(), tvec = tvecs[i].clone();
    rvec.convertTo(rvec, CV_64F);
    tvec.convertTo(tvec, CV_64F);
    try
    {
      cv::solvePnPRefineLM(object, image, K, cv::noArray(), rvec, tvec);
    }
    catch (const cv::Exception&)
    {
      // keep the unrefined IPPE solution
    }
    const Eigen::Isometry3d T = fromRvecTvec(rvec, tvec);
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
