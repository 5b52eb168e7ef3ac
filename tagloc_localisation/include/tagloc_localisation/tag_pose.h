/**
 * @file tag_pose.h
 * @brief Pose of one tag in the camera frame from its four corners (both planar solutions, IPPE).
 */
#pragma once

#include <Eigen/Geometry>
#include <array>
#include <optional>
#include <string>

#include "tagloc_localisation/camera_model.h"
#include "tagloc_localisation/detector.h"
#include "tagloc_localisation/se3.h"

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

/**
 * @brief Jacobian of a tag's 4 corner pixels (distorted pixels, u v interleaved, order of tagCornersInTagFrame) with
 * respect to the right perturbation T_cam_tag * fromVector(delta), delta = [t, rotvec] in the tag frame (metres,
 * radians): the pinhole projection in closed form, the lens distortion through CameraModel::distortionJacobian at
 * `linearise_at` (distorted pixels, e.g. the measured corners) or, when that is nullptr, at the projected corners.
 * @return nothing when a corner is not in front of the camera or a linearisation point cannot be undistorted.
 */
std::optional<Eigen::Matrix<double, 8, 6>> tagCornerJacobian(
    const Eigen::Isometry3d& T_cam_tag, double size, const CameraModel& camera,
    const std::array<Eigen::Vector2d, 4>* linearise_at = nullptr);

/**
 * @brief The corner Fisher information of a tag pose, sum_k J_k^T C_k^-1 J_k, with J = tagCornerJacobian (same
 * perturbation and linearisation) and C_k the covariance of corner k (distorted pixels^2). Its inverse is the
 * Cramer-Rao bound of T_cam_tag in that perturbation; the information of any pose the corners depend on follows by
 * the chain rule (se3.h's adjoint), e.g. the localiser's pose covariance (fused_pose.h) and registration's pair bound.
 * @return nothing when tagCornerJacobian gives none, or a C_k is not positive definite.
 */
std::optional<Matrix6d> tagPoseInformation(const Eigen::Isometry3d& T_cam_tag, double size, const CameraModel& camera,
                                           const std::array<Eigen::Matrix2d, 4>& corner_covariances,
                                           const std::array<Eigen::Vector2d, 4>* linearise_at = nullptr);

/**
 * @brief How consistent a corner-noise model is at the pose level: the NEES d^T I d of the tag pose error d = I^-1
 * sum_k J_k^T C_k^-1 e_k that corner errors e_k (measured - exact, pixels) imply, linearised at the exact pose
 * T_cam_tag (J, I as tagPoseInformation at the projected corners). 6 on average for a model that holds over the
 * 6 dof, whatever the correlation of the corners' errors does to the per-corner figures. Used by the evaluation
 * tools against the renderer's exact corners.
 * @return nothing when tagPoseInformation gives none
 */
std::optional<double> impliedPoseNees(const Eigen::Isometry3d& T_cam_tag, double size, const CameraModel& camera,
                                      const std::array<Eigen::Matrix2d, 4>& corner_covariances,
                                      const std::array<Eigen::Vector2d, 4>& corner_errors);

/**
 * @brief The quality gates of one tag observation: the one set that both registration and localisation apply
 * (registration with these defaults, read from its ~max_hamming ... ~image_border parameters; the localiser builds
 * them from LocaliserParams, where 0 disables a gate). A gate whose threshold is infinite (minimum: -infinity) never
 * rejects.
 */
struct QualityGates
{
  int max_hamming = 0;                  ///< corrected bits
  double min_decision_margin = 30.0;    ///< AprilTag decoder margin
  double max_reprojection_error = 1.5;  ///< RMS corner error of the chosen solution, pixels
  /// best/alt reprojection error; near 1 = the two planar solutions tie. 1.0 keeps ambiguous views: the consensus
  /// of all frames of the pair then chooses their planar solution (registration's estimatePair).
  double max_ambiguity_ratio = 1.0;
  double max_viewing_angle = 1.2217;  ///< radians (70 deg) between tag normal and the ray to the camera
  double min_distance = 0.2;          ///< metres
  double max_distance = 6.0;          ///< metres
  /// Every corner at least this many pixels inside the image (borderDistance): a tag cut by the border is found with
  /// a corner pulled onto it.
  double image_border = 2.0;
};

/// The gates, in the order checkGates applies them; kPass when all pass.
enum class GateResult
{
  kPass,
  kHamming,
  kDecisionMargin,
  kReprojectionError,
  kAmbiguity,
  kViewingAngle,
  kDistance,
  kOutsideImage,
};
constexpr int kNumGateResults = 8;

/// Short human name of a gate ("reprojection error > 1.50 px", ...) with the threshold it compares against.
std::string describeGate(GateResult result, const QualityGates& gates);

/// Smallest distance of a corner to the image border (pixel centres at 0 .. width-1, 0 .. height-1), pixels; not a
/// number when a corner is not.
double borderDistance(const std::array<Eigen::Vector2d, 4>& corners, const CameraModel& camera);

/**
 * @brief First gate an observation fails, or kPass. Order: hamming, decision margin, border (borderDistance >=
 * image_border), viewing angle, distance, reprojection error, ambiguity ratio; a quantity that is not a number fails
 * its gate when the gate is on (the decision margin's excepted).
 */
GateResult checkGates(const TagObservation& obs, const CameraModel& camera, const QualityGates& gates);

/// Viewing angle (radians) of a tag at T_cam_tag: angle between the tag's +z and the ray from tag to camera.
double viewingAngle(const Eigen::Isometry3d& T_cam_tag);

}  // namespace tagloc
