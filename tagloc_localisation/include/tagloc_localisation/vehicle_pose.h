/**
 * @file vehicle_pose.h
 * @brief The paper's localisation algebra: Eq. 5 (vehicle pose from one tag) and Eq. 6 (most reliable tag).
 */
#pragma once

#include <Eigen/Geometry>
#include <vector>

#include "tagloc_localisation/tag_pose.h"

namespace tagloc
{
/**
 * @brief Eq. 5: T_world_base = T_world_tag * inv(T_cam_tag) * inv(T_base_cam)
 * (H_b^I = H_i^I H_c^i H_b^c, with H_b^c = inv(T_base_cam) the body in the camera frame).
 * @param T_world_tag the tag's map pose
 * @param T_cam_tag the tag seen by the camera
 * @param T_base_cam the camera mount: pose of the camera frame in the base frame
 */
Eigen::Isometry3d vehiclePoseFromTag(const Eigen::Isometry3d& T_world_tag, const Eigen::Isometry3d& T_cam_tag,
                                     const Eigen::Isometry3d& T_base_cam);

/// Eq. 5's camera half: T_world_cam = T_world_tag * inv(T_cam_tag), the camera pose one tag gives.
Eigen::Isometry3d cameraPoseFromTag(const Eigen::Isometry3d& T_world_tag, const Eigen::Isometry3d& T_cam_tag);

/// Eq. 5's mount half: T_world_base = T_world_cam * inv(T_base_cam), the vehicle pose of a camera pose (however that
/// was estimated: one tag, or the fused corners of several).
Eigen::Isometry3d vehiclePoseFromCamera(const Eigen::Isometry3d& T_world_cam, const Eigen::Isometry3d& T_base_cam);

/**
 * @brief Eq. 6 made explicit. For each tag: lambda = distance camera-tag (metres), kappa = viewing angle (radians,
 * 0 = frontal, see viewingAngle()); score = lambda / distance_scale + kappa / angle_scale. The paper's argmin over
 * the pair (lambda, kappa) is this weighted sum: with the defaults 1 m and 0.5 rad, a view 0.5 rad (28.6 deg) more
 * oblique costs as much as 1 m more distance. Ties go to the lower index.
 */
struct TagChoiceWeights
{
  double distance_scale = 1.0;  ///< metres
  double angle_scale = 0.5;     ///< radians
};

/// Eq. 6 score of one observation (lower is more reliable).
double reliabilityScore(const TagObservation& observation, const TagChoiceWeights& weights = {});

/// Index of the most reliable observation by reliabilityScore, or -1 when empty.
int mostReliableTag(const std::vector<TagObservation>& observations, const TagChoiceWeights& weights = {});

}  // namespace tagloc
