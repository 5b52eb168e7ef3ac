/**
 * @file camera_model.h
 * @brief Pinhole camera with plumb_bob (radial-tangential) or equidistant (fisheye) distortion, as in
 * sensor_msgs/CameraInfo. Pixel coordinates follow OpenCV: the centre of pixel (u, v) is at (u, v).
 */
#pragma once

#include <Eigen/Core>
#include <optional>
#include <string>
#include <vector>

namespace tagloc
{
enum class DistortionModel
{
  kNone,         ///< no distortion (empty D or all zero)
  kPlumbBob,     ///< k1 k2 t1 t2 k3 [k4 k5 k6] (OpenCV's radial-tangential, "plumb_bob" / "rational_polynomial")
  kEquidistant,  ///< k1 k2 k3 k4 (OpenCV fisheye, "equidistant")
};

class CameraModel
{
public:
  /**
   * @brief Builds a camera from CameraInfo fields.
   * @param K row-major 3x3 intrinsic matrix (fx 0 cx; 0 fy cy; 0 0 1)
   * @param distortion_model "plumb_bob", "rational_polynomial", "equidistant", or "" / "none"
   * @param D distortion coefficients
   * @param error set to a sentence saying what is wrong when the result is empty
   * @return the camera, or nothing when K is zero (uncalibrated), not finite, the model unknown or D the wrong size.
   */
  static std::optional<CameraModel> create(int width, int height, const std::vector<double>& K,
                                           const std::string& distortion_model, const std::vector<double>& D,
                                           std::string* error);

  /// Undistorted camera without distortion.
  static CameraModel pinhole(int width, int height, double fx, double fy, double cx, double cy);

  int width() const
  {
    return width_;
  }
  int height() const
  {
    return height_;
  }
  double fx() const
  {
    return fx_;
  }
  double fy() const
  {
    return fy_;
  }
  double cx() const
  {
    return cx_;
  }
  double cy() const
  {
    return cy_;
  }
  DistortionModel model() const
  {
    return model_;
  }
  const std::vector<double>& distortion() const
  {
    return D_;
  }

  /// Pixel of a point in the camera frame (z > 0), distortion applied.
  Eigen::Vector2d project(const Eigen::Vector3d& p_cam) const;

  /// Distorted pixel of normalised undistorted image coordinates (x/z, y/z).
  Eigen::Vector2d distortNormalised(const Eigen::Vector2d& xy) const;

  /**
   * @brief d(distorted pixel) / d(normalised undistorted coordinates) at xy (pixels per normalised unit), by central
   * differences of distortNormalised with step h (normalised units; 1e-6 is about 5e-4 px at f = 500 px).
   */
  Eigen::Matrix2d distortionJacobian(const Eigen::Vector2d& xy, double h = 1e-6) const;

  /// Normalised undistorted coordinates (x/z, y/z) of a distorted pixel (iterated to 1e-12).
  Eigen::Vector2d undistortToNormalised(const Eigen::Vector2d& pixel) const;

  /// Pixel in the ideal (distortion-free) camera with the same K.
  Eigen::Vector2d undistortPixel(const Eigen::Vector2d& pixel) const;

private:
  int width_ = 0;
  int height_ = 0;
  double fx_ = 0, fy_ = 0, cx_ = 0, cy_ = 0;
  DistortionModel model_ = DistortionModel::kNone;
  std::vector<double> D_;
};

}  // namespace tagloc
