/**
 * @file registration_ros.h
 * @brief ROS skin of the registration: camera subscription, the ~register_pair / ~save_map / ~reset services,
 * tf world_frame -> tag_<id>, ~markers and the live ~detections. The estimation itself is tagloc::Registrar
 * (ROS-free).
 *
 * Threads: images arrive on the node handle's callback queue (the nodelet manager's); the services run on their own
 * queue with one AsyncSpinner thread, so a register_pair call can wait (bounded, in ROS time) for frames while the
 * image callback keeps running. While a call collects frames every image is processed; otherwise images are
 * processed for the ~detections preview only, at most ~preview_rate per second (wall time) and only while someone
 * subscribes.
 */
#pragma once

#include <diagnostic_updater/diagnostic_updater.h>
#include <image_transport/image_transport.h>
#include <ros/callback_queue.h>
#include <ros/ros.h>
#include <sensor_msgs/CameraInfo.h>
#include <sensor_msgs/Image.h>
#include <std_srvs/Trigger.h>
#include <tagloc_msgs/RegisterPair.h>
#include <tagloc_msgs/SaveMap.h>
#include <tf2_ros/static_transform_broadcaster.h>

#include <array>
#include <chrono>
#include <condition_variable>
#include <memory>
#include <mutex>
#include <optional>
#include <set>
#include <string>
#include <vector>

#include "tagloc_localisation/camera_model.h"
#include "tagloc_localisation/detector.h"
#include "tagloc_registration/registrar.h"

namespace tagloc
{
class RegistrationRos
{
public:
  /**
   * @param nh topics (relative names, remapped in the launch file): camera/image_raw, camera/camera_info
   * @param pnh parameters, services and ~markers
   * @param name logger name (the nodelet's name)
   */
  RegistrationRos(const ros::NodeHandle& nh, const ros::NodeHandle& pnh, const std::string& name);
  ~RegistrationRos();
  RegistrationRos(const RegistrationRos&) = delete;
  RegistrationRos& operator=(const RegistrationRos&) = delete;

  /// Reads the parameters and, when they are all valid, subscribes and advertises. False (and nothing started,
  /// the reason logged with NODELET_FATAL) on a bad parameter.
  bool start();

  /// Logger name for the NODELET_* macros.
  const std::string& getName() const
  {
    return name_;
  }

private:
  /// Per-tag counts of one registration request.
  struct TagStats
  {
    unsigned seen = 0;    ///< images in which the tag was detected
    unsigned passed = 0;  ///< ... and passed the gates
    std::array<unsigned, kNumGateResults> failed{};
  };
  struct Request
  {
    unsigned long serial = 0;  ///< tells a call from an earlier call of the same pair
    int parent = -1;
    int child = -1;
    unsigned min_frames = 0;
    ros::Time start;
    bool active = false;
    bool done = false;
    unsigned images = 0;        ///< images processed for this request
    unsigned both_seen = 0;     ///< images with both tags detected
    unsigned old_images = 0;    ///< stamped before the call: ignored
    unsigned bad_images = 0;    ///< encoding or camera_info problems
    std::string image_problem;  ///< the last of those
    TagStats parent_stats, child_stats;
    std::vector<PairFrame> frames;
  };

  bool readParameters();
  void imageCallback(const sensor_msgs::ImageConstPtr& image, const sensor_msgs::CameraInfoConstPtr& info);
  /// Counts an image the running call (serial) could not use: bad encoding, size or camera_info.
  void countBadImage(unsigned long serial, const std::string& problem);
  /// True when a frame no call needs should be processed for ~detections now (rate-bounded; image thread only).
  bool previewDue();
  /// Reports, once, images whose header frame_id differs from ~camera_frame; the diagnostics follow the frame
  /// (image thread only).
  void checkCameraFrame(const std::string& frame_id);
  /// Camera from camera_info (cached while it does not change); nullptr and a reason when invalid.
  const CameraModel* cameraFor(const sensor_msgs::CameraInfo& info, std::string* error);
  bool registerPairCallback(tagloc_msgs::RegisterPair::Request& req, tagloc_msgs::RegisterPair::Response& res);
  bool saveMapCallback(tagloc_msgs::SaveMap::Request& req, tagloc_msgs::SaveMap::Response& res);
  bool resetCallback(std_srvs::Trigger::Request& req, std_srvs::Trigger::Response& res);
  /// Message explaining why a request collected too few frames.
  std::string explainFailure(const Request& r, double timeout) const;
  /// Diagnostics: the map (tags, edges, unconnected tags), the last call, the camera.
  void diagnose(diagnostic_updater::DiagnosticStatusWrapper& status);
  /// tf world_frame -> tag_<id> (one static broadcaster, one vector), ~markers and ~report from the registrar.
  void publishMap();

  ros::NodeHandle nh_;
  ros::NodeHandle pnh_;
  std::string name_;

  // Parameters.
  std::string tag_family_ = "tag36h11";
  double tag_size_ = 0.224;
  int reference_tag_ = 0;
  std::string world_frame_ = "map";
  std::string map_path_;
  int min_frames_ = 15;
  double timeout_ = 5.0;
  double clock_stall_timeout_ = 10.0;
  int queue_size_ = 5;
  double preview_rate_ = 5.0;                          ///< Hz (wall), 0 = off
  std::string camera_frame_ = "camera_optical_frame";  ///< expected image frame_id (only checked), "" = no check
  QualityGates gates_;
  DetectorParams detector_params_;
  RegistrarParams registrar_params_;

  std::unique_ptr<Detector> detector_;
  std::unique_ptr<Registrar> registrar_;

  // Camera cache (image thread only).
  std::optional<CameraModel> camera_;
  sensor_msgs::CameraInfo camera_info_;
  std::string camera_error_;
  std::chrono::steady_clock::time_point next_preview_;  ///< (image thread only)
  bool camera_frame_reported_ = false;                  ///< (image thread only)
  std::optional<std::string> last_frame_id_;            ///< (image thread only)

  // Shared between the image thread and the service thread.
  std::mutex mutex_;
  std::condition_variable frames_cv_;
  Request request_;
  unsigned long calls_ = 0;  ///< register_pair calls started (Request::serial)
  bool shutting_down_ = false;
  std::set<int> connected_;     ///< tags connected to the reference in the current map (~detections in_map)
  std::string frame_mismatch_;  ///< the camera frame report (diagnostics), empty while the frames agree
  std::string camera_problem_;  ///< camera_info problem of the last image (diagnostics), empty when fine
  std::string image_topic_;

  std::mutex map_mutex_;  ///< registrar_ (services only, but publishMap may be called from either)

  std::unique_ptr<image_transport::ImageTransport> it_;
  image_transport::CameraSubscriber camera_sub_;
  ros::CallbackQueue service_queue_;
  std::unique_ptr<ros::AsyncSpinner> service_spinner_;
  ros::ServiceServer register_srv_, save_srv_, reset_srv_;
  ros::Publisher markers_pub_;
  ros::Publisher report_pub_;
  ros::Publisher detections_pub_;
  diagnostic_updater::Updater diagnostics_;
  ros::Timer diagnostics_timer_;
  std::string last_call_;  ///< outcome of the last register_pair (diagnostics)
  bool last_call_ok_ = true;
  AddPairResult last_loop_;  ///< the last accepted pair that closed a loop (closes_loop false: none yet)
  tf2_ros::StaticTransformBroadcaster tf_broadcaster_;
};

}  // namespace tagloc
