/**
 * @file test_poses.h
 * @brief Poses shared by the core gtests.
 */
#pragma once

#include <Eigen/Geometry>

namespace tagloc_test
{
/// T_cam_tag of a tag at (x, y, z) in the camera frame, facing the camera and tilted about its own x then y axes.
/// Frontal: tag +z toward the camera (camera -z), tag +x = camera +x, tag +y = camera -y.
inline Eigen::Isometry3d facing(double x, double y, double z, double tilt_x, double tilt_y)
{
  Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
  const Eigen::Matrix3d frontal = Eigen::Vector3d(1, -1, -1).asDiagonal();
  T.linear() = frontal * (Eigen::AngleAxisd(tilt_x, Eigen::Vector3d::UnitX()) *
                          Eigen::AngleAxisd(tilt_y, Eigen::Vector3d::UnitY()))
                             .toRotationMatrix();
  T.translation() = Eigen::Vector3d(x, y, z);
  return T;
}
}  // namespace tagloc_test
