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
#include <ros/ros.h>
#include <sensor_msgs/CameraInfo.h>
#include <sensor_msgs/Image.h>
#include <std_srvs/Trigger.h>
#include <tf2_ros/buffer.h>
#include <tf2_ros/static_transform_broadcaster.h>
#include <tf2_ros/transform_broadcaster.h>
#include <tf2_ros/transform_listener.h>

#include <nav_msgs/Path.h>
#include <memory>
#include <mutex>
#include <optional>
#include <string>

#include "tagloc_localisation/camera_model.h"
#include "tagloc_localisation/detector.h"
#include "tagloc_localisation/fused_pose.h"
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
  int path_max_length = 10000;  ///< poses kept in ~path (0 = unbounded)
  DetectorParams detector;      ///< the full-frame detector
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
  bool readParameters();
  bool loadMap(const std::string& path, std::string* message);
  void broadcastMap();
  void imageCallback(const sensor_msgs::ImageConstPtr& image, const sensor_msgs::CameraInfoConstPtr& info);
  bool reloadMap(std_srvs::Trigger::Request& req, std_srvs::Trigger::Response& res);
  void diagnose(diagnostic_updater::DiagnosticStatusWrapper& stat);
  const CameraModel* cameraFor(const sensor_msgs::CameraInfo& info, std::string* error);

  ros::NodeHandle nh_, pnh_;
  std::string name_;
  bool ok_ = false;
  LocalisationRosParams params_;

  std::mutex mutex_;  ///< guards everything below (image callbacks, service and diagnostics may run concurrently)
  std::unique_ptr<TagTracker> tracker_;  ///< full-frame and window detectors
  Localiser localiser_;
  std::optional<TagMap> map_;
  std::string map_error_;
  std::string map_file_;
  std::optional<CameraModel> camera_;
  sensor_msgs::CameraInfo camera_info_;  ///< the info camera_ was built from
  bool warned_frame_ = false;
  bool warned_world_ = false;
  nav_msgs::Path path_;

  tf2_ros::Buffer tf_buffer_;
  std::unique_ptr<tf2_ros::TransformListener> tf_listener_;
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
  unsigned long frames_in_ = 0, frames_with_pose_ = 0, frames_without_pose_ = 0, frames_with_map_tag_no_pose_ = 0;
  unsigned long outliers_ = 0, ambiguous_ = 0, full_frames_ = 0, lost_frames_ = 0;
  int last_tags_seen_ = 0, last_tags_used_ = 0;
  double time_sum_ms_ = 0.0, time_max_ms_ = 0.0, detect_sum_ms_ = 0.0, estimate_sum_ms_ = 0.0;
  unsigned long time_count_ = 0;
  std::string last_problem_;
};

}  // namespace tagloc
