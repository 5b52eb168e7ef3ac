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
 * corner residuals (pixel residual / corner_sigma_px, distortion accounted for) with respect to e. With the fused
 * estimator's motion filter (LocaliserParams::motion_filter) that is each image's measurement, and the published
 * pose and covariance are the filter's (PoseEstimate::image_* keep the image's own).
 */
#pragma once

#include <Eigen/Eigenvalues>
#include <Eigen/Geometry>
#include <optional>
#include <string>
#include <vector>

#include "tagloc_localisation/attitude.h"
#include "tagloc_localisation/camera_model.h"
#include "tagloc_localisation/corner_noise.h"
#include "tagloc_localisation/motion_filter.h"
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
  /// > 0: every corner gets this standard deviation per image axis (pixels) and the corner-noise model is off;
  /// 0 (default): each corner's covariance comes from the corner-noise model `noise` (corner_noise.h).
  double corner_sigma_px = 0.0;
  CornerNoiseParams noise;  ///< the corner-noise model (its fixed_sigma_px is set from corner_sigma_px)
  /// Quality gates on each detection before it is used (0 disables a gate): the core's one QualityGates and checkGates
  /// (tag_pose.h), in its order, with these thresholds.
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
  /// Fused: ... or when its corners' chi-square against where the single-tag pose predicts them, with that pose's
  /// own covariance, is below this (8 degrees of freedom; 26.1 = 99.9 %).
  double hypothesis_chi2 = 26.1;
  /// Fused, with two or more tags in a candidate pose: a tag whose corners' chi-square under that pose exceeds this
  /// quantile of the chi-square with its own redundancy (its 8 coordinates less its share of the pose's 6 degrees of
  /// freedom) has more noise than its corner model says (motion blur, a bias of a small, far or grazing tag): its
  /// corner covariances are scaled by chi-square / redundancy and the pose solved again, until every tag passes;
  /// the pose's covariance takes the scales. Probability in [0, 1); 0 = off (every tag keeps its model).
  double tag_noise_test = 0.99;
  /// Fused, "the image decides": a candidate pose whose corner chi-square (all usable tags, each capped at its
  /// outlier level) exceeds the best candidate's by more than this is rejected by the image, whatever the past says
  /// (9.2 = odds of 100:1). Only candidates within it are ties that the history of the hypothesis tracks breaks.
  double decisive_chi2 = 9.2;
  /// Fused: a hypothesis track (one planar branch followed over the images) lives while it is updated at least
  /// this often (s); 0 = no tracks, every image on its own.
  double prior_max_age = 1.0;
  /// Fused: motion allowed between consecutive images for a candidate to continue a track (1 sigma), metres / rad.
  double prior_translation_sigma = 0.1;
  double prior_rotation_sigma = 0.1;
  /// Fused: memory of a track's evidence (s): each image's chi-square excess is added to the track's score, which
  /// decays by exp(-dt / evidence_time).
  double evidence_time = 3.0;
  /// Fused: a pose whose alternatives (the other candidate poses the image leaves within decisive_chi2, weighed by
  /// their tracks' history) keep a probability above this is refused (no pose: refused_ambiguous) instead of being
  /// published with the mixture's covariance; 1 = never refused. The default refuses every ambiguous pose (the
  /// ambiguous flag's 1 %): measured in docs/accuracy/localisation.md.
  double max_alternative_probability = 0.01;
  /// Fused: the covariance of a pose on one tag (no attitude prior) is carried from the tag's frame to the published
  /// convention through the exact map by sigma points (fused_pose.cpp, loneTagCovariance) instead of linearised:
  /// the tag turning about its centre moves the vehicle on a circle. false = linearised.
  bool lone_tag_sigma_points = true;
  /// Fused, with an AttitudePrior: the prior is an outlier for this image, and not used, when the best joint cost
  /// (corners and prior, each candidate solved again with it) exceeds the corners' best alone by more than this: no
  /// candidate pose agrees with both (16 = 99.97 % for 2 degrees of freedom, 99.89 % for 3 with a heading).
  double attitude_gate_chi2 = 16.0;
  /// Fused, with an AttitudePrior left out (attitude_gate_chi2): true (default) refuses the pose (refused_attitude:
  /// the corners and the attitude sensor disagree, and on the rendered sequences it is the corners that are wrong:
  /// blurred or tiny tags); false publishes the corners' own pose.
  bool refuse_attitude_conflict = true;
  /// Fused: the published pose is the constant-velocity motion filter's (motion_filter.h) over the images' poses: the
  /// directions an image measures badly (a single far tag's swing) come from the images before it, the image's own
  /// pose restarts it when the two disagree (its gate). false: each image's pose alone.
  bool motion_filter = true;
  MotionFilterParams motion;  ///< the motion filter's noise, gate and gap
  int max_iterations = 20;    ///< Ceres iterations per solve
  /// Fused: how many of the best-scoring distinct single-tag planar solutions are refined per image (the live tracks'
  /// poses are refined too); 1 = only the best.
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
  /// Fused, kUsed: the factor its corner covariances were scaled by (LocaliserParams::tag_noise_test; 1 = its model)
  double noise_scale = 1.0;
  std::string reason;  ///< human-readable detail for kGated / kOutlier, and for a kUsed tag whose noise was scaled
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
  /// The image left another candidate pose within decisive_chi2 whose probability (image and track history) is
  /// above 1 %: the covariance is the mixture's, about this pose, so that it covers the alternative.
  bool ambiguous = false;
  double alternative_probability = 0.0;  ///< probability of the candidates other than this pose (0..1)
  int candidates = 0;                    ///< distinct candidate poses the image left within decisive_chi2
  /// Not valid only because alternative_probability exceeds max_alternative_probability: T_world_cam, T_world_base,
  /// covariance and the tags' reports are those of the likeliest pose (e.g. for tracking windows), not to publish.
  bool refused_ambiguous = false;
  /// Not valid only because the attitude prior was left out and refuse_attitude_conflict is set: the rest is as for
  /// refused_ambiguous.
  bool refused_attitude = false;
  /// Fused with an AttitudePrior: it entered the choice between candidates, the pose and its covariance...
  bool attitude_used = false;
  /// ... or no candidate pose agreed with both it and the corners (attitude_gate_chi2): left out of this image.
  bool attitude_rejected = false;
  bool heading_used = false;    ///< the prior had a heading, and it was used
  double attitude_chi2 = -1.0;  ///< the prior's chi-square against the chosen candidate before the prior pulled it
                                ///< (2 dof, 3 with a heading); -1 when not used
  std::string message;          ///< why there is no pose, when !valid
  /// The pose from this image alone, before the motion filter, and its covariance (equal to T_world_cam,
  /// T_world_base and covariance when the filter is off or restarted at this image): what a filter downstream (the
  /// odometry, the IMU's heading tie) takes, as it does not repeat the previous images.
  Eigen::Isometry3d image_T_world_cam = Eigen::Isometry3d::Identity();
  Eigen::Isometry3d image_T_world_base = Eigen::Isometry3d::Identity();
  Matrix6d image_covariance = Matrix6d::Zero();
  /// What this image did to the motion filter (valid fused poses with LocaliserParams::motion_filter only).
  std::optional<MotionUpdate> motion;
};

/**
 * @brief Covariance of T_world_base (file comment's convention) from the corners of the given tags: (J^T J)^-1 with
 * J the Jacobian of the whitened corner residuals (each corner's pixel residual through the inverse square root of
 * its covariance, pixels^2) with respect to [dp, dtheta]. Distortion enters through the local Jacobian of the
 * distortion at each corner.
 * @param tags map tags, with detections[i] the detection of tags[i]
 * @return nothing when there are no corners or J^T J is singular.
 */
std::optional<Matrix6d> poseCovariance(const Eigen::Isometry3d& T_world_base, const Eigen::Isometry3d& T_base_cam,
                                       const CameraModel& camera, const std::vector<MapTag>& tags,
                                       const std::vector<Detection>& detections,
                                       const std::vector<CornerCovariances>& corner_covariances);

/// The same with one isotropic corner sigma (pixels per axis) for every corner.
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
 * @brief Per-image pose estimator. The fused estimator follows each planar branch that the images leave open as a
 * track with its accumulated evidence: the image decides between candidates it can tell apart, the tracks only
 * break its ties (fused_pose.cpp, estimateFused). Not thread-safe; one instance per image stream.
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
    noise_ = CornerNoiseModel(noiseParams(params));
    motion_ = MotionFilter(params.motion);
  }

  /**
   * @brief Pose of base in world for one image.
   * @param observations the tags detected in the image (any ids; ids not in the map are reported, never used)
   * @param map the tag map (world frame)
   * @param camera the image's camera
   * @param T_base_cam camera mount: pose of the camera frame in the base frame
   * @param stamp image time, seconds (for the prior's age; a stamp older than the prior's clears it)
   * @param attitude the vehicle's attitude sensor for this image (attitude.h: gravity's direction, maybe a heading),
   * or nullptr (no sensor, or a map without gravity); fused only (best_tag is the paper's single-tag estimate and
   * ignores it)
   */
  PoseEstimate estimate(const std::vector<TagObservation>& observations, const TagMap& map, const CameraModel& camera,
                        const Eigen::Isometry3d& T_base_cam, double stamp, const AttitudePrior* attitude = nullptr);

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
                               const std::vector<CornerCovariances>& covariances, const TagMap& map,
                               const CameraModel& camera, const Eigen::Isometry3d& T_base_cam,
                               PoseEstimate result) const;
  PoseEstimate estimateFused(const std::vector<TagObservation>& observations, const std::vector<int>& usable,
                             const std::vector<CornerCovariances>& covariances, const TagMap& map,
                             const CameraModel& camera, const Eigen::Isometry3d& T_base_cam, double stamp,
                             const AttitudePrior* attitude, PoseEstimate result);

  static CornerNoiseParams noiseParams(const LocaliserParams& params);

  /// One planar branch followed over the images: its last pose and its accumulated chi-square excess.
  struct Track
  {
    Eigen::Isometry3d T_world_cam = Eigen::Isometry3d::Identity();
    double stamp = 0.0;
    double score = 0.0;
  };

  LocaliserParams params_;
  double tag_noise_z_ = 0.0;  ///< the standard normal quantile of params_.tag_noise_test (0 when the test is off)
  CornerNoiseModel noise_;
  MotionFilter motion_;
  std::vector<Track> tracks_;
  bool has_prior_ = false;
  double prior_stamp_ = 0.0;
  Eigen::Isometry3d prior_T_world_cam_ = Eigen::Isometry3d::Identity();
};

}  // namespace tagloc
