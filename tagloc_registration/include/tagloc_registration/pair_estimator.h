/**
 * @file pair_estimator.h
 * @brief ROS-free estimation of one registered tag pair (the paper's Eq. 3 over many frames): per-frame quality
 * gates, the choice of planar-pose solution, robust averaging, spread and a Cramer-Rao bound.
 *
 * Naming: T_a_b is the pose of frame b in frame a (H_b^a). Lengths in metres, angles in radians, pixels in the
 * OpenCV convention. Covariances of a pose are over a right perturbation T * fromVector(delta), delta = [t, rotvec]
 * expressed in the pose's own (child) frame.
 */
#pragma once

#include <Eigen/Eigenvalues>
#include <Eigen/Geometry>
#include <string>
#include <vector>

#include "tagloc_localisation/camera_model.h"
#include "tagloc_localisation/se3.h"
#include "tagloc_localisation/tag_pose.h"
#include "tagloc_registration/gravity_estimator.h"

namespace tagloc
{
/// One frame in which both tags of the pair passed the gates (parent and child as the pair is oriented).
struct PairFrame
{
  double stamp = 0.0;  ///< seconds
  TagObservation parent;
  TagObservation child;
  CameraModel camera = CameraModel::pinhole(1, 1, 1, 1, 0, 0);  ///< the camera the frame was seen with
  FrameAiding aiding;  ///< the vehicle's IMU (gravity) and pressure sensor (depth) at the frame, when used
};

/// The same frame with parent and child exchanged (for the inverted pair).
PairFrame swapped(const PairFrame& frame);

struct PairEstimatorParams
{
  unsigned min_inliers = 5;                ///< fewer frames left after outlier rejection fail
  double min_inlier_fraction = 0.5;        ///< and fewer than this fraction of the frames fail too
  double max_translation_std = 0.10;       ///< metres: per-frame spread above this fails (views disagree)
  double max_rotation_std = 0.0524;        ///< radians (3 deg)
  double outlier_mad_k = 4.0;              ///< reject frames beyond k * 1.4826 * MAD from the median
  double outlier_min_translation = 0.005;  ///< never reject closer than this (metres)
  double outlier_min_rotation = 0.01;      ///< radians
  double consensus_translation = 0.15;     ///< metres: frames within this agree (solution choice)
  double consensus_rotation = 0.15;        ///< radians
  double corner_sigma = 0.0;               ///< pixel noise of a corner for the bound; 0 = estimated from the residuals
};

struct PairEstimate
{
  bool ok = false;
  std::string error;  ///< why not ok (what to do)
  Eigen::Isometry3d T_parent_child = Eigen::Isometry3d::Identity();
  unsigned frames_total = 0;                     ///< frames given
  unsigned frames_used = 0;                      ///< inliers averaged
  std::vector<bool> inlier;                      ///< per input frame
  std::vector<int> solution;                     ///< per frame: 0 best/best, 1 alt parent, 2 alt child, 3 both alt
  unsigned alternative_solutions_used = 0;       ///< inlier frames that needed a non-best planar solution
  PoseSpread spread;                             ///< of the inlier frames about the result
  double corner_sigma = 0.0;                     ///< pixels, used for the bound (given or estimated)
  Matrix6d covariance_bound = Matrix6d::Zero();  ///< Cramer-Rao bound of the averaged T_parent_child
  double bound_translation = 0.0;                ///< sqrt(trace) of its translation block, metres
  double bound_rotation = 0.0;                   ///< sqrt(trace) of its rotation block, radians
  double frame_bound_translation = 0.0;          ///< RMS single-frame bound (compare with spread.translation_std)
  double frame_bound_rotation = 0.0;
};

/**
 * @brief Fisher information of one tag's pose from its four corners (right perturbation of T_cam_tag): the core's
 * tagPoseInformation (tag_pose.h, distortion linearised at the projected corners) with independent isotropic corner
 * noise corner_sigma (pixels); zero when a corner is not in front of the camera.
 */
Matrix6d tagPoseInformation(const Eigen::Isometry3d& T_cam_tag, double size, const CameraModel& camera,
                            double corner_sigma);

/// Single-frame covariance of T_parent_child = inv(T_cam_parent) T_cam_child from the two tags' covariances.
Matrix6d relativePoseCovariance(const Eigen::Isometry3d& T_cam_parent, const Matrix6d& cov_parent,
                                const Eigen::Isometry3d& T_cam_child, const Matrix6d& cov_child);

/**
 * @brief Robust T_parent_child from frames: for every frame the four combinations of the two planar solutions
 * are candidates; the candidate most frames agree with fixes the solution of each frame; frames beyond
 * outlier_mad_k MADs of the median are dropped; the rest are averaged (averagePoses). Fails (ok = false, error
 * says what to do) on too few frames left or a spread above the limits.
 */
PairEstimate estimatePair(const std::vector<PairFrame>& frames, const PairEstimatorParams& params);

}  // namespace tagloc
