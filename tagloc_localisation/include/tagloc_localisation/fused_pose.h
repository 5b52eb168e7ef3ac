/**
 * @file fused_pose.h
 * @brief Vehicle pose in the world frame from the tags of one image (ROS-free): the paper's single-tag estimate
 * (Eq. 5 with the tag chosen by Eq. 6) and a fused estimate from the corners of all visible map tags at once,
 * each with a 6x6 covariance from the corner-noise model.
 *
 * Frames: world = the map's world frame, cam = the image's optical frame, base = the vehicle body frame.
 * T_a_b is the pose of frame b in frame a (p_a = T_a_b * p_b). Lengths in metres, angles in radians, pixels in the
 * OpenCV convention (centre of pixel (u, v) at (u, v)), times in seconds.
 *
 * Covariance convention (the one geometry_msgs/PoseWithCovariance documents: x, y, z, then rotation about the fixed
 * X, Y, Z axes): the 6-vector error e = [dp, dtheta] with
 *   p_true = p_est + dp                      (dp: position error of base in world, world axes, metres)
 *   R_true = Exp(dtheta) * R_est             (dtheta: small rotation about the world's fixed X, Y, Z axes, radians)
 * where (R_est, p_est) = T_world_base. The covariance is E[e e^T] = (J^T J)^-1 with J the Jacobian of the whitened
 * corner residuals (pixel residual / corner_sigma_px, distortion accounted for) with respect to e.
 */
#pragma once

#include <Eigen/Eigenvalues>
#include <Eigen/Geometry>
#include <optional>
#include <string>
#include <vector>

#include "tagloc_localisation/camera_model.h"
#include "tagloc_localisation/se3.h"
#include "tagloc_localisation/tag_map.h"
#include "tagloc_localisation/tag_pose.h"
#include "tagloc_localisation/vehicle_pose.h"

namespace tagloc
{
enum class Estimator
{
  kFused,    ///< one pose from the corners of all map tags in view (default)
  kBestTag,  ///< the paper: Eq. 5 with the single tag chosen by Eq. 6
};

/// "fused" / "best_tag".
const char* estimatorName(Estimator estimator);

/// Parses "fused" or "best_tag"; false for anything else.
bool parseEstimator(const std::string& name, Estimator* estimator);

struct LocaliserParams
{
  Estimator estimator = Estimator::kFused;
  /// Standard deviation of a detected corner, per image axis, pixels (the corner-noise model of the covariance).
  double corner_sigma_px = 0.5;
  /// Quality gates on each detection before it is used (0 disables a gate).
  double min_decision_margin = 0.0;      ///< AprilTag decision margin
  double max_tag_reprojection_px = 3.0;  ///< RMS corner error of the tag's own best single-tag solution, pixels
  double max_distance = 0.0;             ///< camera-to-tag distance, metres
  double max_viewing_angle = 0.0;        ///< radians (0 = frontal)
  /// A detection with a corner closer than this to the image border is not used (a tag cut by the border is found
  /// with a corner pulled onto the border), pixels; 0 disables.
  double min_border_distance_px = 3.0;
  /// Fused: a tag whose RMS corner error under the fused pose exceeds this is dropped (moved or damaged tag), pixels.
  double outlier_threshold_px = 3.0;
  /// Fused: a tag counts as consistent with a single-tag hypothesis when its RMS corner error under it is below
  /// this (pixels); looser than outlier_threshold_px because a single tag's pose extrapolates worse.
  double hypothesis_gate_px = 15.0;
  /// Fused: the previous pose is a prior for choosing between planar solutions when it is at most this old (s);
  /// 0 disables the prior.
  double prior_max_age = 1.0;
  double prior_translation_sigma = 0.1;  ///< metres
  double prior_rotation_sigma = 0.1;     ///< radians
  /// Fused: with a fresh prior and a single tag used, no pose when the jump from the previous pose, normalised by the
  /// pose's covariance plus the prior sigmas (a 6-dof chi-square), exceeds this (the view is ambiguous and the pose
  /// would flip); default = chi-square(6) 99.9 %; 0 disables.
  double prior_gate = 22.5;
  int max_iterations = 20;  ///< Ceres iterations per solve
  /// Fused: how many of the best-scoring distinct single-tag hypotheses are refined (the refined pose with the
  /// lowest capped reprojection cost wins); 1 = only the best.
  int max_hypotheses = 4;
  TagChoiceWeights weights;  ///< Eq. 6 weights
};

/// Why a detection was or was not used.
enum class TagStatus
{
  kUsed,       ///< contributed to the pose
  kNotInMap,   ///< id not in the map: never used
  kGated,      ///< failed a quality gate (reason says which)
  kOutlier,    ///< fused: its corners disagree with the fused pose (moved or damaged tag)
  kNotChosen,  ///< best_tag: a map tag that Eq. 6 did not choose
};

const char* tagStatusName(TagStatus status);

struct TagReport
{
  int id = -1;
  TagStatus status = TagStatus::kNotInMap;
  double rms_px = -1.0;  ///< RMS corner error under the final pose, pixels (-1 when there is no pose)
  std::string reason;    ///< human-readable detail for kGated / kOutlier
};

struct PoseEstimate
{
  bool valid = false;
  Eigen::Isometry3d T_world_base = Eigen::Isometry3d::Identity();
  Eigen::Isometry3d T_world_cam = Eigen::Isometry3d::Identity();
  Matrix6d covariance = Matrix6d::Zero();  ///< see the file comment: [x y z, rot X Y Z], base in world
  std::vector<TagReport> tags;             ///< one per input observation, same order
  int num_used = 0;
  int initial_tag = -1;      ///< id of the tag the estimate started from (-1: from the previous pose)
  bool initial_alt = false;  ///< the start used that tag's second planar solution
  double rms_px = 0.0;       ///< RMS corner error of the used tags under the pose, pixels
  bool ambiguous = false;    ///< no pose because a single-tag view jumped from the previous pose
  std::string message;       ///< why there is no pose, when !valid
};

/**
 * @brief Covariance of T_world_base (file comment's convention) from the corners of the given tags: (J^T J)^-1 with
 * J the Jacobian of the corner residuals / sigma with respect to [dp, dtheta]. Distortion enters through the local
 * Jacobian of the distortion at each corner.
 * @param tags map tags, with detections[i] the detection of tags[i]
 * @return nothing when there are no corners or J^T J is singular.
 */
std::optional<Matrix6d> poseCovariance(const Eigen::Isometry3d& T_world_base, const Eigen::Isometry3d& T_base_cam,
                                       const CameraModel& camera, const std::vector<MapTag>& tags,
                                       const std::vector<Detection>& detections, double corner_sigma_px);

/**
 * @brief Error of an estimate in the covariance's convention: e = [p_true - p_est, Log(R_true * R_est^T)].
 */
Vector6d poseError(const Eigen::Isometry3d& T_world_base_true, const Eigen::Isometry3d& T_world_base_est);

/// Normalised estimation error squared e^T C^-1 e (6 degrees of freedom); infinity when C is singular.
double nees(const Vector6d& error, const Matrix6d& covariance);

/**
 * @brief Per-image pose estimator. Keeps the previous fused pose as a prior for planar-ambiguity resolution.
 * Not thread-safe; one instance per image stream.
 */
class Localiser
{
public:
  explicit Localiser(const LocaliserParams& params = {});

  const LocaliserParams& params() const
  {
    return params_;
  }
  void setParams(const LocaliserParams& params)
  {
    params_ = params;
  }

  /**
   * @brief Pose of base in world for one image.
   * @param observations the tags detected in the image (any ids; ids not in the map are reported, never used)
   * @param map the tag map (world frame)
   * @param camera the image's camera
   * @param T_base_cam camera mount: pose of the camera frame in the base frame
   * @param stamp image time, seconds (for the prior's age; a stamp older than the prior's clears it)
   */
  PoseEstimate estimate(const std::vector<TagObservation>& observations, const TagMap& map, const CameraModel& camera,
                        const Eigen::Isometry3d& T_base_cam, double stamp);

  /// Forget the previous pose (e.g. after a new map is loaded).
  void reset();

  /**
   * @brief The camera pose of the last image that got a pose, and that image's time (s): the prior of the fused
   * estimator, and what a tracking detector can predict tag positions from. False when there is none.
   */
  bool previousPose(Eigen::Isometry3d* T_world_cam, double* stamp) const
  {
    if (!has_prior_)
    {
      return false;
    }
    *T_world_cam = prior_T_world_cam_;
    *stamp = prior_stamp_;
    return true;
  }

private:
  PoseEstimate estimateBestTag(const std::vector<TagObservation>& observations, const std::vector<int>& usable,
                               const TagMap& map, const CameraModel& camera, const Eigen::Isometry3d& T_base_cam,
                               PoseEstimate result) const;
  PoseEstimate estimateFused(const std::vector<TagObservation>& observations, const std::vector<int>& usable,
                             const TagMap& map, const CameraModel& camera, const Eigen::Isometry3d& T_base_cam,
                             double stamp, PoseEstimate result) const;

  LocaliserParams params_;
  bool has_prior_ = false;
  double prior_stamp_ = 0.0;
  Eigen::Isometry3d prior_T_world_cam_ = Eigen::Isometry3d::Identity();
};

}  // namespace tagloc
