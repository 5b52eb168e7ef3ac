/**
 * @file tag_pose.h
 * @brief Pose of one tag in the camera frame from its four corners (both planar solutions, IPPE).
 */
#pragma once

#include <Eigen/Geometry>
#include <array>
#include <optional>

#include "tagloc_localisation/camera_model.h"
#include "tagloc_localisation/detector.h"

namespace tagloc
{
struct TagObservation
{
  Detection detection;                                              ///< the raw detection (distorted pixels)
  double size = 0.0;                                                ///< tag edge, metres
  std::array<Eigen::Vector2d, 4> normalised;                        ///< undistorted normalised corners (x/z, y/z)
  Eigen::Isometry3d T_cam_tag = Eigen::Isometry3d::Identity();      ///< best planar solution
  Eigen::Isometry3d T_cam_tag_alt = Eigen::Isometry3d::Identity();  ///< the other planar solution
  double reprojection_error = 0.0;      ///< RMS over the corners of the best solution, pixels
  double reprojection_error_alt = 0.0;  ///< same for the other solution, pixels
  double ambiguity_ratio = 0.0;         ///< reprojection_error / reprojection_error_alt (0 = clear, 1 = ambiguous)
  double distance = 0.0;                ///< |t| of T_cam_tag, metres
  double viewing_angle = 0.0;           ///< angle between tag +z and the ray tag -> camera, radians
};

/**
 * @brief Both planar pose solutions of a tag (OpenCV IPPE_SQUARE on the undistorted corners, each refined by
 * Levenberg-Marquardt on the pixel reprojection error), the better one first.
 * @return nothing when the corners are degenerate or no solution puts the tag in front of the camera.
 */
std::optional<TagObservation> estimateTagPose(const Detection& detection, double size, const CameraModel& camera);

/// RMS pixel distance between the corners of a tag at T_cam_tag projected through camera and pixels.
double reprojectionError(const Eigen::Isometry3d& T_cam_tag, double size, const CameraModel& camera,
                         const std::array<Eigen::Vector2d, 4>& pixels);

/// Viewing angle (radians) of a tag at T_cam_tag: angle between the tag's +z and the ray from tag to camera.
double viewingAngle(const Eigen::Isometry3d& T_cam_tag);

}  // namespace tagloc
