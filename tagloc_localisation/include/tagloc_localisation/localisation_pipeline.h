/**
 * @file localisation_pipeline.h
 * @brief The localisation nodelet's work for each image, ROS-free: one call per image (frame in, result out through
 * the result sink). It owns the tracking detector, the background full-frame search, the map, the localiser, the
 * per-tag size choice, the path of published poses and the counters that diagnostics report.
 *
 * Frames: world = the map's world frame, base = the vehicle, cam = the image's optical frame. Times in seconds.
 *
 * Per image (process()): an image with the stamp of the last pose is refused (a repeated image: one pose per
 * instant); a stamp going back is a restart (e.g. a bag played again), handled by the localiser; nothing usable without
 * a map (the tags are still reported from a background search now and then); with tracking, the windows of the tracked
 * tags, or, when nothing is tracked (start, loss, old pose), this image's full frame in the caller's thread (an
 * acquisition), then tag poses and the fused pose; a periodic full-frame search runs on the worker thread and seeds
 * windows for the tags the tracking does not cover. Without tracking, every image is a full-frame detection in the
 * caller's thread.
 *
 * Thread safety: every public member may be called from any thread. Results are handed to the sink with the
 * pipeline's lock held, in the order their poses are decided (a result never goes back in time): the sink must not
 * call back into the pipeline.
 */
#pragma once

#include <Eigen/Geometry>
#include <chrono>
#include <cstdint>
#include <deque>
#include <functional>
#include <memory>
#include <mutex>
#include <opencv2/core.hpp>
#include <optional>
#include <string>
#include <vector>

#include "tagloc_localisation/attitude.h"
#include "tagloc_localisation/camera_model.h"
#include "tagloc_localisation/detector.h"
#include "tagloc_localisation/fused_pose.h"
#include "tagloc_localisation/localisation_params.h"
#include "tagloc_localisation/tag_map.h"
#include "tagloc_localisation/tag_pose.h"
#include "tagloc_localisation/tag_tracker.h"

namespace tagloc
{
/// One image for the pipeline.
struct PipelineFrame
{
  cv::Mat gray;                               ///< 8-bit grey image (read only; may view user's pixels)
  std::shared_ptr<const CameraModel> camera;  ///< the image's camera (its size is the image's)
  double stamp = 0.0;                         ///< s, the image's stamp
  std::string frame_id;                       ///< the image's frame, for the camera mount
  /// the caller's (e.g. the messages), returned with the result; keeps gray's pixels alive while a background
  /// search reads them
  /// The IMU's attitude at the image's stamp and the camera <- IMU rotation (the wrapper's, from its Imu messages and
  /// tf); none without an IMU or when no sample is near the stamp. With a map that has gravity it is the fused
  /// estimator's prior (AttitudeAiding).
  std::optional<ImuAttitude> imu;
  std::shared_ptr<const void> user;
  /// when the image arrived: the per-frame time in the counters is from here to its result
  std::chrono::steady_clock::time_point received = std::chrono::steady_clock::now();
};

/// One detected tag of a result.
struct PipelineTag
{
  Detection detection;
  std::optional<TagObservation> pose;  ///< H_tag^camera with `size`; empty when no pose could be computed
  double size = 0.0;                   ///< metres: the map's size of the tag, or tag_size for a tag not in it
  bool in_map = false;
  bool used = false;  ///< used by the published pose
  TagStatus status = TagStatus::kNotInMap;
  std::string reason;  ///< why a tag was gated or dropped as an outlier
};

/// What the pipeline made of one image.
struct PipelineResult
{
  std::shared_ptr<const PipelineFrame> frame;
  std::vector<PipelineTag> tags;  ///< every tag detected, in the map or not
  PoseEstimate estimate;          ///< valid: a pose to publish (T_world_base, covariance)
  bool late = false;              ///< from a background search (the image is older than the newest image)
  std::string problem;            ///< why there is no pose, when a map tag was seen but estimate is not valid
  std::string error;              ///< a background search failed (what() of its exception): nothing else is set
  /// the image was not processed: its stamp is that of the last pose (a repeated image; a second pose of one instant
  /// would be a second tf of one stamp). Nothing else is set.
  std::string refused;
};

/// Counters and timings for diagnostics (timings since the last takeCounters()).
struct PipelineCounters
{
  unsigned long frames_in = 0, frames_with_pose = 0, frames_with_map_tag_no_pose = 0, frames_dropped = 0;
  unsigned long outliers = 0, ambiguous = 0, full_frames = 0, lost_frames = 0;
  unsigned long searches = 0, acquisitions = 0, late_poses = 0, stale_results = 0, seeded_windows = 0;
  unsigned long full_res_windows = 0, windows = 0;
  unsigned long acquisition_fallbacks = 0;  ///< acquisitions whose coarse full frame found no map tag
  unsigned long repeated_stamps = 0;        ///< images refused: the stamp of the last pose again
  unsigned long refused_ambiguous = 0;      ///< poses refused: alternatives above max_alternative_probability
  unsigned long noise_scaled = 0;           ///< used tags whose corner noise tag_noise_test scaled up
  unsigned long attitude_used = 0;          ///< estimates with the IMU's attitude prior in them
  unsigned long heading_used = 0;           ///< ... with its heading too (the IMU's yaw tied to the world's)
  unsigned long attitude_rejected = 0;      ///< estimates whose prior no candidate agreed with (left out)
  unsigned long refused_attitude = 0;       ///< ... and refused for it (refuse_attitude_conflict)
  unsigned long attitude_missing = 0;       ///< frames of a map with gravity but no IMU attitude at their stamp
  int last_tags_seen = 0, last_tags_used = 0;
  double time_sum_ms = 0.0, time_max_ms = 0.0, detect_sum_ms = 0.0, estimate_sum_ms = 0.0;
  double search_sum_ms = 0.0, search_max_ms = 0.0;
  unsigned long time_count = 0, search_count = 0;
};

/**
 * @brief The published poses for ~path: at most max_length (0 = unbounded), oldest dropped first, and a flag that
 * says whether it changed since it was last taken (it is republished only then). T is the caller's stamped pose.
 */
template <class T>
class PoseHistory
{
public:
  explicit PoseHistory(int max_length = 0) : max_length_(max_length) {}
  void add(T pose)
  {
    poses_.push_back(std::move(pose));
    while (max_length_ > 0 && static_cast<int>(poses_.size()) > max_length_)
    {
      poses_.pop_front();
    }
    changed_ = true;
  }
  /// Copies the poses into *out and clears the flag; false (nothing copied) when nothing changed.
  bool takeIfChanged(std::vector<T>* out)
  {
    if (!changed_)
    {
      return false;
    }
    changed_ = false;
    out->assign(poses_.begin(), poses_.end());
    return true;
  }
  std::size_t size() const
  {
    return poses_.size();
  }

private:
  int max_length_;
  std::deque<T> poses_;
  bool changed_ = false;
};

/// REP-105: the transform world -> odom that makes world -> odom -> base equal the pose world -> base.
inline Eigen::Isometry3d worldToOdom(const Eigen::Isometry3d& T_world_base, const Eigen::Isometry3d& T_base_odom)
{
  return T_world_base * T_base_odom;
}

class LocalisationPipeline
{
public:
  using Sink = std::function<void(const PipelineResult&)>;
  /// The camera mount T_base_cam of the frame's camera (frame_id) at its stamp; false with *error set when unknown.
  using MountLookup =
      std::function<bool(const PipelineFrame& frame, Eigen::Isometry3d* T_base_cam, std::string* error)>;

  /**
   * @param params checked (checkParameters) and finalised parameters
   * @param mount the camera mount, asked only for frames that see a map tag
   * @param sink receives every result (see the file comment)
   * @param error set when nothing is returned (the detector rejected its parameters)
   */
  static std::unique_ptr<LocalisationPipeline> create(const LocalisationParams& params, MountLookup mount, Sink sink,
                                                      std::string* error);
  /// Stops the background search first (its result touches everything else).
  ~LocalisationPipeline();

  /**
   * @brief Loads the map file: a file that does not load, is of another family or has no tag leaves the map in use
   * as it was. On success the localiser and the tracking restart from nothing.
   * @param message what happened, for the log and the service response
   * @param warning set (once per pipeline) when the map's world frame is not params.world_frame
   */
  bool loadMap(const std::string& path, std::string* message, std::string* warning);

  /// A copy of the map in use (empty before one loaded), its number of tags (0 without a map) and its file.
  std::optional<TagMap> map() const;
  std::size_t mapTagCount() const;
  std::string mapFile() const;
  /// Why there is no map (empty when one is in use).
  std::string mapError() const;

  /// One image (the caller's thread): the result, if any, goes to the sink before this returns.
  void process(std::shared_ptr<const PipelineFrame> frame);

  /// An image the caller could not make a frame of (camera_info, size, encoding): counted in, kept as the problem.
  void rejected(const std::string& problem);
  /// An image lost to an exception (counted as dropped, kept as the problem).
  void dropped(const std::string& problem);

  const LocalisationParams& params() const
  {
    return params_;
  }

  /// The counters, with the timings reset.
  PipelineCounters takeCounters();
  /// The last problem (why the last frame without a pose had none).
  std::string lastProblem() const;

private:
  LocalisationPipeline(const LocalisationParams& params, MountLookup mount, Sink sink);
  void acquire(const std::shared_ptr<const PipelineFrame>& frame, bool lost);
  bool startSearch(const std::shared_ptr<const PipelineFrame>& frame, FullFrameSearch::Purpose purpose);
  /// The search thread's callback: searchResult() with any exception turned into a reported error.
  void searchDone(FullFrameSearch::Result&& result);
  void searchResult(const FullFrameSearch::Result& result);
  /// Tag poses, the fused pose and the result to the sink; true when it had a pose. Caller holds mutex_.
  bool localise(const std::shared_ptr<const PipelineFrame>& frame, const std::vector<Detection>& detections, bool late);

  LocalisationParams params_;
  MountLookup mount_;
  Sink sink_;

  mutable std::mutex mutex_;  ///< guards everything below
  std::unique_ptr<TagTracker> tracker_;
  Localiser localiser_;
  AttitudeAiding aiding_;
  std::optional<TagMap> map_;
  unsigned long map_generation_ = 0;  ///< counts map loads: a search result of an older map is dropped
  std::string map_error_ = "no map loaded yet";
  std::string map_file_;
  bool warned_world_ = false;
  double last_pose_stamp_ = -1.0;  ///< stamp of the last pose (a later search result that is older is dropped)
  PipelineCounters counters_;
  std::string last_problem_;

  /// Full-frame searches off the caller's thread (declared last: destroyed first, before what its results touch).
  std::unique_ptr<FullFrameSearch> search_;
};

}  // namespace tagloc
