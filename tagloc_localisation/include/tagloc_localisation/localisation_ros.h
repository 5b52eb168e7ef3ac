/**
 * @file localisation_ros.h
 * @brief ROS skin of the localiser: subscriptions, tf2, publishers, the map's static tf, ~reload_map and diagnostics.
 * Used by the nodelet tagloc_localisation/LocalisationNodelet and by the standalone node tagloc_localisation_node.
 * Topics, services and parameters: tagloc_localisation/README.md.
 */
#pragma once

#include <diagnostic_updater/diagnostic_updater.h>
#include <diagnostic_updater/update_functions.h>
#include <image_transport/image_transport.h>
#include <ros/callback_queue.h>
#include <ros/ros.h>
#include <sensor_msgs/CameraInfo.h>
#include <sensor_msgs/Image.h>
#include <std_srvs/Trigger.h>
#include <tf2_ros/buffer.h>
#include <tf2_ros/static_transform_broadcaster.h>
#include <tf2_ros/transform_broadcaster.h>
#include <tf2_ros/transform_listener.h>

#include <cv_bridge/cv_bridge.h>
#include <nav_msgs/Path.h>
#include <deque>
#include <memory>
#include <mutex>
#include <optional>
#include <string>

#include "tagloc_localisation/camera_model.h"
#include "tagloc_localisation/detector.h"
#include "tagloc_localisation/fused_pose.h"
#include "tagloc_localisation/ros_common.h"
#include "tagloc_localisation/tag_map.h"
#include "tagloc_localisation/tag_tracker.h"

namespace tagloc
{
/// All parameters of the localisation nodelet (private namespace), read and checked by readParameters().
struct LocalisationRosParams
{
  std::string map_path;
  std::string world_frame = "map";
  std::string base_frame = "base_link";
  std::string camera_frame = "camera_optical_frame";
  std::string odom_frame;  ///< empty: publish world -> base
  bool publish_tf = true;
  double tag_size = 0.224;  ///< metres, for detected tags that are not in the map (reported only)
  int queue_size = 5;
  int path_max_length = 10000;        ///< poses kept in ~path (0 = unbounded)
  double path_publish_rate = 2.0;     ///< Hz: ~path is republished at most this often (when it changed)
  double diagnostics_min_rate = 1.0;  ///< Hz: input/output rate below this is a diagnostics warning
  DetectorParams detector;            ///< the full-frame detector
  TagTrackerParams tracker;
  LocaliserParams localiser;
};

class LocalisationRos
{
public:
  /**
   * @param nh topics (image, camera_info) are resolved in it
   * @param pnh private handle: parameters, ~pose, ~path, ~detections, ~reload_map
   * @param name logger name (the nodelet's name)
   * Never throws; a bad parameter is logged with NODELET_FATAL and nothing is subscribed (ok() is false).
   */
  LocalisationRos(ros::NodeHandle nh, ros::NodeHandle pnh, const std::string& name);

  /// Stops the full-frame search thread first (its results touch everything else).
  ~LocalisationRos();

  /// False when a parameter was rejected (the nodelet then does nothing).
  bool ok() const
  {
    return ok_;
  }

  /// Logger name for the NODELET_* macros.
  const std::string& getName() const
  {
    return name_;
  }

private:
  /// One image on its way through: the messages, the grey view of the image (shared with the message when mono8)
  /// and its camera.
  struct Frame
  {
    sensor_msgs::ImageConstPtr image;
    sensor_msgs::CameraInfoConstPtr info;
    cv_bridge::CvImageConstPtr gray;
    std::shared_ptr<const CameraModel> camera;
  };

  bool readParameters();
  bool loadMap(const std::string& path, std::string* message);
  void broadcastMap();
  /// The subscriber's callback: processImage() with every exception caught and reported (the frame is dropped).
  void imageCallback(const sensor_msgs::ImageConstPtr& image, const sensor_msgs::CameraInfoConstPtr& info);
  void processImage(const sensor_msgs::ImageConstPtr& image, const sensor_msgs::CameraInfoConstPtr& info);
  /// Checks the camera, the size and the encoding and makes the grey view; false (reported) when the frame is unusable.
  bool prepareFrame(const sensor_msgs::ImageConstPtr& image, const sensor_msgs::CameraInfoConstPtr& info, Frame* frame);
  /// Nothing tracked: the full frame of this frame, in the callback, then localise() (caller holds mutex_).
  void acquire(const Frame& frame, bool lost);
  /// Hands the frame to the full-frame search thread; false when it is busy.
  bool startSearch(const std::shared_ptr<const Frame>& frame, FullFrameSearch::Purpose purpose);
  /// A full-frame search finished (search thread): seeds the tracker, or localises the frame it searched.
  void searchDone(FullFrameSearch::Result&& result);
  /// Tag poses, fused pose, publishing; returns true when a pose was published. Caller holds mutex_.
  bool localise(const Frame& frame, const std::vector<Detection>& detections);
  bool mountOf(const Frame& frame, Eigen::Isometry3d* T_base_cam);
  void publishDetections(const Frame& frame, const std::vector<Detection>& detections,
                         const std::vector<std::optional<TagObservation>>& poses,
                         const std::vector<int>& observation_of, const PoseEstimate& estimate);
  void publishPose(const Frame& frame, const PoseEstimate& estimate);
  void publishTf(const Eigen::Isometry3d& T_world_base, const ros::Time& stamp);
  void publishPath(const ros::SteadyTimerEvent&);
  bool reloadMap(std_srvs::Trigger::Request& req, std_srvs::Trigger::Response& res);
  void diagnose(diagnostic_updater::DiagnosticStatusWrapper& stat);
  /// The camera of info (camera_cache_), or nullptr with *error set; *changed: info differs from the previous one.
  std::shared_ptr<const CameraModel> cameraFor(const sensor_msgs::CameraInfo& info, std::string* error, bool* changed);

  ros::NodeHandle nh_, pnh_;
  std::string name_;
  bool ok_ = false;
  LocalisationRosParams params_;

  /// Guards everything below (image callbacks, the search thread's results, the service, the path timer and
  /// diagnostics may run concurrently).
  std::mutex mutex_;
  std::unique_ptr<TagTracker> tracker_;  ///< window detectors (and the full frame of the plain path)
  Localiser localiser_;
  std::optional<TagMap> map_;
  unsigned long map_generation_ = 0;  ///< counts map loads: a search result of an older map is dropped
  std::string map_error_;
  std::string map_file_;
  CameraInfoCache camera_cache_;               ///< the camera of the last camera_info
  std::shared_ptr<const CameraModel> camera_;  ///< a copy of camera_cache_'s, shared with the frames using it
  bool warned_frame_ = false;
  bool warned_world_ = false;
  double last_pose_stamp_ = -1.0;  ///< image stamp of the last published pose (a later search result is older: dropped)
  std::deque<geometry_msgs::PoseStamped> path_;
  bool path_changed_ = false;
  ros::SteadyTimer path_timer_;

  tf2_ros::Buffer tf_buffer_;
  // tf messages on a queue of their own, spun by one thread that waits for them (waking at most 10 times a second when
  // idle): on the nodelet's queue, the Noetic generation's roscpp (1.15) delivers the /tf_static of another node only
  // partly to a manager that also publishes /tf_static (the camera mount never arrived). Declared in the order that
  // stops the thread first.
  ros::CallbackQueue tf_queue_;
  std::unique_ptr<tf2_ros::TransformListener> tf_listener_;
  std::unique_ptr<ros::AsyncSpinner> tf_spinner_;
  tf2_ros::TransformBroadcaster tf_broadcaster_;
  tf2_ros::StaticTransformBroadcaster static_broadcaster_;

  std::unique_ptr<image_transport::ImageTransport> it_;
  image_transport::CameraSubscriber camera_sub_;
  ros::Publisher pose_pub_, path_pub_, detections_pub_;
  ros::ServiceServer reload_srv_;

  // Diagnostics.
  diagnostic_updater::Updater updater_;
  double min_rate_ = 0.0, max_rate_ = 1e9;
  std::unique_ptr<diagnostic_updater::FrequencyStatus> input_rate_, output_rate_;
  ros::Timer diag_timer_;
  unsigned long frames_in_ = 0, frames_with_pose_ = 0, frames_with_map_tag_no_pose_ = 0, frames_dropped_ = 0;
  unsigned long outliers_ = 0, ambiguous_ = 0, full_frames_ = 0, lost_frames_ = 0;
  unsigned long searches_ = 0, acquisitions_ = 0, late_poses_ = 0, stale_results_ = 0, seeded_windows_ = 0;
  unsigned long full_res_windows_ = 0, windows_ = 0;
  int last_tags_seen_ = 0, last_tags_used_ = 0;
  double time_sum_ms_ = 0.0, time_max_ms_ = 0.0, detect_sum_ms_ = 0.0, estimate_sum_ms_ = 0.0;
  double search_sum_ms_ = 0.0, search_max_ms_ = 0.0;
  unsigned long time_count_ = 0, search_count_ = 0;
  std::string last_problem_;

  /// Full-frame searches off the image callback (declared last: destroyed first, before what its results touch).
  std::unique_ptr<FullFrameSearch> search_;
};

}  // namespace tagloc
