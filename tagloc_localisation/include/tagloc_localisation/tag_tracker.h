/**
 * @file tag_tracker.h
 * @brief Tracking detector (ROS-free): detects map tags in small windows around where they are predicted from the
 * last camera poses and the map, at full resolution, and falls back to a full-frame detection on loss and every N
 * frames.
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
#include <memory>
#include <opencv2/core.hpp>
#include <string>
#include <vector>

#include "tagloc_localisation/camera_model.h"
#include "tagloc_localisation/detector.h"
#include "tagloc_localisation/tag_map.h"

namespace tagloc
{
struct TagTrackerParams
{
  bool enabled = true;        ///< false: every frame is a full-frame detection (the plain path)
  int full_frame_every = 60;  ///< a full-frame detection at least every this many frames (0 = only on loss)
  /// quad_decimate inside the windows (1 = full resolution; 2, the default, measured more accurate on the lab bag and
  /// faster: docs/PERFORMANCE.md)
  double window_quad_decimate = 2;
  double margin_fraction = 0.5;     ///< window = predicted box grown by this fraction of its size on each side
  double min_margin_px = 16.0;      ///< ... and by at least this many pixels
  double min_tag_px = 8.0;          ///< a tag predicted smaller than this (box side, pixels) gets no window
  double max_prediction_age = 0.5;  ///< s: an older last pose is not used (full frame instead)
  bool constant_velocity = true;    ///< extrapolate the motion of the last two poses (else: the last pose)
};

/// What one detect() call did.
struct TrackedFrame
{
  std::vector<Detection> detections;  ///< sorted by id, corners in full-image pixels
  bool full_frame = false;            ///< a full-frame detection ran (alone or after the windows found nothing)
  bool lost = false;                  ///< windows were searched but found no map tag (so the full frame ran)
  int predicted = 0;                  ///< map tags predicted in view
  int candidates = 0;                 ///< map tags that passed the cheap visibility test
  std::vector<cv::Rect> windows;      ///< searched windows (merged), empty for a full-frame-only frame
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

  /// Forgets the motion history (the next frame is a full-frame detection).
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
  const Detector& windowDetector() const
  {
    return *window_;
  }

private:
  TagTracker() = default;
  struct TrackedTag
  {
    int id = -1;
    Eigen::Vector3d centre_world = Eigen::Vector3d::Zero();
    Eigen::Vector3d normal_world = Eigen::Vector3d::UnitZ();  ///< tag z axis (out of the face)
    double radius = 0.0;                                      ///< half diagonal, metres
    std::array<Eigen::Vector3d, 4> corners_world;
  };

  TagTrackerParams params_;
  std::unique_ptr<Detector> full_, window_;
  std::vector<TrackedTag> tags_;
  std::string family_;
  int history_ = 0;  ///< poses recorded (0, 1 or 2+)
  double stamp_last_ = 0.0, stamp_prev_ = 0.0;
  Eigen::Isometry3d T_world_cam_last_ = Eigen::Isometry3d::Identity(),
                    T_world_cam_prev_ = Eigen::Isometry3d::Identity();
  int frames_since_full_ = 0;
};

}  // namespace tagloc
