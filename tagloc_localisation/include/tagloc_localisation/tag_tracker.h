/**
 * @file tag_tracker.h
 * @brief Tracking detector (ROS-free): detects map tags in small windows around where they are predicted from the
 * last camera poses and the map, and falls back to a full-frame detection on loss and every N frames; and
 * FullFrameSearch, the worker thread that runs those full-frame detections off the caller's thread.
 *
 * Frames: world = the map's world frame, cam = the image's optical frame. T_world_cam = pose of the camera in the
 * world. Pixels in the OpenCV convention. Times in seconds.
 *
 * Per-frame cost does not depend on the map's size beyond one cheap visibility test per map tag (centre in front of
 * the camera, inside a cone around the optical axis, facing the camera, near enough to be seen): the full corner
 * projection is done only for the tags that pass it.
 */
#pragma once

#include <Eigen/Geometry>
#include <condition_variable>
#include <functional>
#include <memory>
#include <mutex>
#include <opencv2/core.hpp>
#include <string>
#include <thread>
#include <vector>

#include "tagloc_localisation/camera_model.h"
#include "tagloc_localisation/detector.h"
#include "tagloc_localisation/tag_map.h"

namespace tagloc
{
struct TagTrackerParams
{
  bool enabled = true;  ///< false: every frame is a full-frame detection (the plain path)
  /// a full-frame detection at least every this many frames (0 = only on loss); with a FullFrameSearch (the
  /// nodelet) it runs in the background and its tags seed windows (searchDue())
  int full_frame_every = 60;
  /// with a FullFrameSearch: a background full-frame search at least every this many seconds (0 = frames only)
  double search_period = 0.8;
  /// quad_decimate inside the windows of tags predicted at least small_tag_px large (1 = full resolution; 2, the
  /// default, measured as accurate and 3x faster: docs/PERFORMANCE.md)
  double window_quad_decimate = 2;
  /// a window holding a tag predicted smaller than this (box side, pixels) is searched at full resolution
  /// (quad_decimate 1): far tags that decimation would lose (0 = never)
  double small_tag_px = 48.0;
  double margin_fraction = 0.5;     ///< window = predicted box grown by this fraction of its size on each side
  double min_margin_px = 16.0;      ///< ... and by at least this many pixels
  double min_tag_px = 8.0;          ///< a tag predicted smaller than this (box side, pixels) gets no window
  double max_prediction_age = 0.5;  ///< s: an older last pose is not used (full frame instead)
  /// quad_decimate of the acquisition (acquire(): the full frame when nothing is tracked); when it finds no map tag
  /// the full-frame detector's quad_decimate runs on the same image (0, the default = that one only). Coarser is
  /// faster (3: about half of 2's time) and finds the near tags, the far ones come from the background search's
  /// seeds; but its first pose is of fewer tags (docs/PERFORMANCE.md: worse in turbid water).
  double acquisition_quad_decimate = 0.0;
  bool constant_velocity = true;  ///< extrapolate the motion of the last two poses (else: the last pose)
};

/// What one detect() call did.
struct TrackedFrame
{
  std::vector<Detection> detections;  ///< sorted by id, corners in full-image pixels
  bool full_frame = false;            ///< a full-frame detection ran (alone or after the windows found nothing)
  bool lost = false;                  ///< windows were searched but found no map tag (so the full frame ran)
  /// track() only: no map tag was found (no recent pose, or the windows found none): a full-frame search is needed
  bool needs_search = false;
  int predicted = 0;                  ///< map tags predicted in view
  int candidates = 0;                 ///< map tags that passed the cheap visibility test
  int seeded = 0;                     ///< windows from the tags of a full-frame search (addSeeds())
  std::vector<cv::Rect> windows;      ///< searched windows (merged), empty for a full-frame-only frame
  std::vector<bool> window_full_res;  ///< per window: searched at quad_decimate 1 (a small tag in it)
  double predict_ms = 0.0;            ///< time of the prediction
  double detect_ms = 0.0;             ///< time in the detector (windows + full frame)
};

class TagTracker
{
public:
  /**
   * @brief Makes a tracker.
   * @param full_frame parameters of the full-frame detector; the window detector uses the same ones except
   * quad_decimate = params.window_quad_decimate
   * @param error set when nothing is returned (bad detector or tracker parameter, named with its value)
   */
  static std::unique_ptr<TagTracker> create(const DetectorParams& full_frame, const TagTrackerParams& params,
                                            std::string* error);

  const TagTrackerParams& params() const
  {
    return params_;
  }

  /// Uses this map for the predictions (copies what it needs) and forgets the motion history.
  void setMap(const TagMap& map);

  /// Forgets the motion history and the seeds (the next frame is a full-frame detection).
  void reset();

  /// Records the camera pose estimated for the image of `stamp` (call after each successful estimate).
  void update(const Eigen::Isometry3d& T_world_cam, double stamp);

  /**
   * @brief Detects the tags of one image: in windows around the predicted map tags when a recent pose is known and
   * no full frame is due, else (or when the windows find no map tag) in the full frame.
   * @param gray 8-bit grey image (never modified)
   * @param camera the image's camera
   * @param stamp image time, s
   */
  TrackedFrame detect(const cv::Mat& gray, const CameraModel& camera, double stamp);

  /**
   * @brief The windows only, never the full frame: windows around the predicted map tags and the seeds
   * (addSeeds()). When no map tag is found (no recent pose, or the windows found none), detections is empty and
   * needs_search is set: the caller runs a full-frame search (FullFrameSearch) and gives its tags to addSeeds(), or
   * its pose to update(). Uses only the window detectors (never the full-frame one).
   * @param gray 8-bit grey image (never modified)
   */
  TrackedFrame track(const cv::Mat& gray, const CameraModel& camera, double stamp);

  /// With track(): true when a background full-frame search is due at `stamp` (full_frame_every frames or
  /// search_period seconds since the last one started, searchStarted()).
  bool searchDue(double stamp) const;

  /// With track(): a full-frame search of the image of `stamp` was started.
  void searchStarted(double stamp);

  /**
   * @brief The tags a full-frame search found in the image of `stamp`: each one that has no predicted window gets a
   * window around its box (grown by the margins, and by twice as much for the frames since) in the next track(),
   * once. Tags the prediction covers are ignored (their windows come from the pose).
   */
  void addSeeds(const std::vector<Detection>& detections, double stamp);

  /**
   * @brief Windows (merged, clipped to the image, origins on a multiple of 8 pixels) around the map tags predicted
   * in view from T_world_cam.
   * @param predicted set to the number of map tags predicted in view; candidates to the number passing the cheap
   * visibility test (both optional)
   */
  std::vector<cv::Rect> predictWindows(const CameraModel& camera, const Eigen::Isometry3d& T_world_cam,
                                       int* predicted = nullptr, int* candidates = nullptr) const;

  /// The camera pose predicted for `stamp` from the history; false when none is recent enough.
  bool predictPose(double stamp, Eigen::Isometry3d* T_world_cam) const;

  const Detector& fullFrameDetector() const
  {
    return *full_;
  }

  /**
   * @brief The acquisition: the full frame at acquisition_quad_decimate, then, when that finds no map tag, at the
   * full-frame detector's (see TagTrackerParams::acquisition_quad_decimate).
   * @param fell_back set to whether the second detection ran
   */
  std::vector<Detection> acquire(const cv::Mat& gray, const CameraModel& camera, bool* fell_back) const;
  const Detector& windowDetector() const
  {
    return *window_;
  }

private:
  TagTracker() = default;
  /// A window and the smallest predicted tag side in it (pixels).
  struct Window
  {
    cv::Rect rect;
    double min_side = 0.0;
  };
  std::vector<Window> predict(const CameraModel& camera, const Eigen::Isometry3d& T_world_cam, int* predicted,
                              int* candidates, std::vector<int>* ids) const;
  Window windowAround(double umin, double vmin, double umax, double vmax, double margin_scale,
                      const cv::Rect& image) const;
  bool isMapTag(int id) const;
  struct TrackedTag
  {
    int id = -1;
    Eigen::Vector3d centre_world = Eigen::Vector3d::Zero();
    Eigen::Vector3d normal_world = Eigen::Vector3d::UnitZ();  ///< tag z axis (out of the face)
    double radius = 0.0;                                      ///< half diagonal, metres
    std::array<Eigen::Vector3d, 4> corners_world;
  };

  TagTrackerParams params_;
  std::unique_ptr<Detector> full_, window_, window_full_res_;
  std::unique_ptr<Detector> acquire_;  ///< at acquisition_quad_decimate; null when it is 0 or the full frame's
  std::vector<TrackedTag> tags_;
  std::vector<Detection> seeds_;  ///< tags of the last full-frame search, for the next track()
  double seeds_stamp_ = 0.0;
  double last_search_stamp_ = -1e300;
  int frames_since_search_ = 0;
  std::string family_;
  int history_ = 0;  ///< poses recorded (0, 1 or 2+)
  double stamp_last_ = 0.0, stamp_prev_ = 0.0;
  Eigen::Isometry3d T_world_cam_last_ = Eigen::Isometry3d::Identity(),
                    T_world_cam_prev_ = Eigen::Isometry3d::Identity();
  int frames_since_full_ = 0;
};

/**
 * @brief A worker thread that runs full-frame detections off the caller's thread: one image at a time, the next one
 * only when the last is done (a busy worker refuses new images). Its detector is its own: nothing else uses it.
 * The result is handed to the `done` callback, on the worker thread. On Linux the thread runs at nice 10: when the
 * cores are busy, the caller's thread (the image callback) goes first.
 */
class FullFrameSearch
{
public:
  /// What a search is for (the caller's tag, returned with the result).
  enum class Purpose
  {
    kAcquire,  ///< no tag is tracked: the image's own pose is computed from the result
    kSeed,     ///< tracking: the result seeds windows for tags the tracking does not cover
  };
  struct Job
  {
    cv::Mat gray;                       ///< 8-bit grey image, read only (a view of `owner`'s pixels)
    std::shared_ptr<const void> owner;  ///< keeps the pixels alive until the search is done
    std::shared_ptr<const void> frame;  ///< the caller's frame (messages), returned with the result
    std::shared_ptr<const CameraModel> camera;
    double stamp = 0.0;
    Purpose purpose = Purpose::kSeed;
    unsigned long generation = 0;  ///< the caller's counter (e.g. the map's), returned with the result
  };
  struct Result
  {
    Job job;
    std::vector<Detection> detections;
    double detect_ms = 0.0;  ///< time of the detection (wall clock of the worker)
    std::string error;       ///< set when the detection threw (what() of the exception); detections empty
  };
  using Done = std::function<void(Result&&)>;

  /**
   * @param params the full-frame detector's parameters
   * @param done called on the worker thread with each result (must not call submit() or the destructor)
   * @param error set when nothing is returned (bad detector parameter)
   */
  static std::unique_ptr<FullFrameSearch> create(const DetectorParams& params, Done done, std::string* error);
  /// Stops the worker after the search in progress (its result is still delivered).
  ~FullFrameSearch();
  FullFrameSearch(const FullFrameSearch&) = delete;
  FullFrameSearch& operator=(const FullFrameSearch&) = delete;

  /// Starts a search of `job` unless one is in progress; false (job dropped) when busy.
  bool submit(Job job);

  /// True while a search runs (or is queued).
  bool busy() const;

private:
  FullFrameSearch() = default;
  void run();

  std::unique_ptr<Detector> detector_;
  Done done_;
  mutable std::mutex mutex_;
  std::condition_variable wake_;
  bool stop_ = false;
  bool has_job_ = false;
  bool running_ = false;
  Job job_;
  std::thread thread_;
};

/**
 * @brief How many map tags a camera at T_world_cam sees wholly: the tag facing the camera, its four corners in front
 * of it and inside the image (through the lens model), its box side at least min_side_px pixels. For an image that
 * gave no pose: with a predicted camera pose, whether its tags were missed (odometry_filter.h,
 * poseWithoutImagePose). Costs four projections per map tag in front of the camera.
 */
int mapTagsInView(const TagMap& map, const CameraModel& camera, const Eigen::Isometry3d& T_world_cam,
                  double min_side_px);

}  // namespace tagloc
