#include "tagloc_localisation/camera_model.h"

#include <Eigen/LU>
#include <cmath>
#include <opencv2/calib3d.hpp>
#include <sstream>

#include "tagloc_localisation/numeric.h"

namespace tagloc
{
namespace
{
bool allZero(const std::vector<double>& v)
{
  for (double x : v)
  {
    if (x != 0.0)
    {
      return false;
    }
  }
  return true;
}
}  // namespace

std::optional<CameraModel> CameraModel::create(int width, int height, const std::vector<double>& K,
                                               const std::string& distortion_model, const std::vector<double>& D,
                                               std::string* error)
{
  auto fail = [error](const std::string& msg) -> std::optional<CameraModel>
  {
    if (error)
    {
      *error = msg;
    }
    return std::nullopt;
  };
  if (K.size() != 9)
  {
    return fail("camera_info K has " + std::to_string(K.size()) + " elements, expected 9");
  }
  for (double k : K)
  {
    if (!std::isfinite(k))
    {
      return fail("camera_info K has a non-finite element");
    }
  }
  if (K[0] == 0.0 || K[4] == 0.0)
  {
    return fail("camera_info K has fx = " + std::to_string(K[0]) + ", fy = " + std::to_string(K[4]) +
                ": the camera is not calibrated (calibrate it, e.g. with camera_calibration, and publish camera_info)");
  }
  if (K[0] < 0.0 || K[4] < 0.0)
  {
    return fail("camera_info K has a negative focal length");
  }
  if (width <= 0 || height <= 0)
  {
    return fail("camera_info has size " + std::to_string(width) + "x" + std::to_string(height));
  }
  for (double d : D)
  {
    if (!std::isfinite(d))
    {
      return fail("camera_info D has a non-finite element");
    }
  }
  CameraModel cam = pinhole(width, height, K[0], K[4], K[2], K[5]);
  if (D.empty() || allZero(D) || distortion_model.empty() || distortion_model == "none")
  {
    if (!D.empty() && !allZero(D) && distortion_model.empty())
    {
      return fail("camera_info has distortion coefficients but no distortion_model");
    }
    return cam;
  }
  if (distortion_model == "plumb_bob" || distortion_model == "rational_polynomial")
  {
    if (D.size() != 4 && D.size() != 5 && D.size() != 8)
    {
      return fail("camera_info distortion_model " + distortion_model + " needs 4, 5 or 8 coefficients in D, got " +
                  std::to_string(D.size()));
    }
    cam.model_ = DistortionModel::kPlumbBob;
    cam.D_ = D;
    cam.D_.resize(8, 0.0);
    return cam;
  }
  if (distortion_model == "equidistant" || distortion_model == "fisheye")
  {
    if (D.size() != 4)
    {
      return fail("camera_info distortion_model equidistant needs 4 coefficients in D, got " +
                  std::to_string(D.size()));
    }
    cam.model_ = DistortionModel::kEquidistant;
    cam.D_ = D;
    return cam;
  }
  return fail("camera_info distortion_model '" + distortion_model +
              "' is not supported (use plumb_bob, rational_polynomial or equidistant)");
}

CameraModel CameraModel::pinhole(int width, int height, double fx, double fy, double cx, double cy)
{
  CameraModel cam;
  cam.width_ = width;
  cam.height_ = height;
  cam.fx_ = fx;
  cam.fy_ = fy;
  cam.cx_ = cx;
  cam.cy_ = cy;
  return cam;
}

Eigen::Vector2d CameraModel::distortNormalised(const Eigen::Vector2d& xy) const
{
  const double x = xy.x(), y = xy.y();
  double xd = x, yd = y;
  if (model_ == DistortionModel::kPlumbBob)
  {
    const double* k = D_.data();  // k1 k2 p1 p2 k3 k4 k5 k6
    const double r2 = x * x + y * y, r4 = r2 * r2, r6 = r4 * r2;
    const double radial = (1.0 + k[0] * r2 + k[1] * r4 + k[4] * r6) / (1.0 + k[5] * r2 + k[6] * r4 + k[7] * r6);
    xd = x * radial + 2.0 * k[2] * x * y + k[3] * (r2 + 2.0 * x * x);
    yd = y * radial + k[2] * (r2 + 2.0 * y * y) + 2.0 * k[3] * x * y;
  }
  else if (model_ == DistortionModel::kEquidistant)
  {
    const double r = std::sqrt(x * x + y * y);
    if (r > 1e-15)
    {
      const double th = std::atan(r), th2 = th * th;
      const double thd = th * (1.0 + th2 * (D_[0] + th2 * (D_[1] + th2 * (D_[2] + th2 * D_[3]))));
      xd = x * thd / r;
      yd = y * thd / r;
    }
  }
  return Eigen::Vector2d(fx_ * xd + cx_, fy_ * yd + cy_);
}

Eigen::Vector2d CameraModel::project(const Eigen::Vector3d& p_cam) const
{
  return distortNormalised(Eigen::Vector2d(p_cam.x() / p_cam.z(), p_cam.y() / p_cam.z()));
}

Eigen::Vector2d CameraModel::undistortToNormalised(const Eigen::Vector2d& pixel) const
{
  Eigen::Vector2d xy((pixel.x() - cx_) / fx_, (pixel.y() - cy_) / fy_);
  if (model_ == DistortionModel::kNone)
  {
    return xy;
  }
  // Initial guess from OpenCV, then Newton on distortNormalised(xy) = pixel to machine precision
  // (OpenCV's own iteration stops after a fixed count, which is short of 1e-12 at strong distortion).
  {
    const cv::Matx33d K(fx_, 0, cx_, 0, fy_, cy_, 0, 0, 1);
    std::vector<cv::Point2d> src{cv::Point2d(pixel.x(), pixel.y())}, dst;
    if (model_ == DistortionModel::kPlumbBob)
    {
      cv::undistortPoints(src, dst, K, D_);
    }
    else
    {
      cv::fisheye::undistortPoints(src, dst, K, D_);
    }
    if (!dst.empty() && std::isfinite(dst[0].x) && std::isfinite(dst[0].y))
    {
      xy = Eigen::Vector2d(dst[0].x, dst[0].y);
    }
  }
  for (int it = 0; it < 20; ++it)
  {
    const Eigen::Vector2d r = distortNormalised(xy) - pixel;
    if (r.norm() < 1e-12)
    {
      break;
    }
    xy -= distortionJacobian(xy, 1e-7).inverse() * r;
  }
  return xy;
}

Eigen::Matrix2d CameraModel::distortionJacobian(const Eigen::Vector2d& xy, double h) const
{
  return centralDifference<2, 2>([this](const Eigen::Vector2d& m) { return distortNormalised(m); }, xy, h);
}

Eigen::Vector2d CameraModel::undistortPixel(const Eigen::Vector2d& pixel) const
{
  const Eigen::Vector2d xy = undistortToNormalised(pixel);
  return Eigen::Vector2d(fx_ * xy.x() + cx_, fy_ * xy.y() + cy_);
}

}  // namespace tagloc
