/**
 * @file registration_ros.h
 * @brief ROS skin of the registration: camera subscription, the ~register_pair / ~save_map / ~reset services,
 * tf world_frame -> tag_<id>, ~markers and the live ~detections. The estimation itself is tagloc::Registrar
 * (ROS-free).
 *
 * Threads: images arrive on the node handle's callback queue (the nodelet manager's); register_pair runs on its own
 * queue with one thread (QueueThread), so a call can wait (bounded, in ROS time) for frames while the image callback
 * keeps running; save_map and reset run on a third queue and thread, so a running call never delays them. The
 * call's logic (which frames count, when it ends, the failure message) is tagloc::PairCollector (ROS-free). While a
 * call collects frames every image is processed; otherwise images are processed for the ~detections preview only, at
 * most ~preview_rate per second (wall time) and only while someone subscribes.
 *
 * With ~imu_topic (and ~pressure_topic) set, the IMU's attitudes (and the pressure sensor's depths) are buffered on
 * the node handle's queue; each image of a call gets the gravity direction in its camera frame (through the tf
 * camera <- Imu frame_id) and the camera's depth (through the tf camera <- ~base_frame), which the registrar turns
 * into the map's gravity and reference depth. A sensor that is missing, late or stopped only leaves images without
 * them (warned, throttled); registration never waits for it.
 */
#pragma once

#include <diagnostic_updater/diagnostic_updater.h>
#include <image_transport/image_transport.h>
#include <ros/callback_queue.h>
#include <ros/ros.h>
#include <sensor_msgs/CameraInfo.h>
#include <sensor_msgs/FluidPressure.h>
#include <sensor_msgs/Image.h>
#include <sensor_msgs/Imu.h>
#include <std_srvs/Trigger.h>
#include <tagloc_msgs/RegisterPair.h>
#include <tagloc_msgs/SaveMap.h>
#include <tf2_ros/buffer.h>
#include <tf2_ros/static_transform_broadcaster.h>
#include <tf2_ros/transform_listener.h>

#include <condition_variable>
#include <map>
#include <memory>
#include <mutex>
#include <optional>
#include <set>
#include <string>
#include <vector>

#include "tagloc_localisation/attitude.h"
#include "tagloc_localisation/camera_model.h"
#include "tagloc_localisation/detector.h"
#include "tagloc_localisation/ros_common.h"
#include "tagloc_registration/pair_collector.h"
#include "tagloc_registration/registrar.h"
#include "tagloc_registration/registration_params.h"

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
  bool readParameters();
  void imageCallback(const sensor_msgs::ImageConstPtr& image, const sensor_msgs::CameraInfoConstPtr& info);
  /// The work of imageCallback (which catches and reports whatever this throws, and drops the frame).
  void processImage(const sensor_msgs::ImageConstPtr& image, const sensor_msgs::CameraInfoConstPtr& info);
  /// Detects the tags, feeds the running call (serial, 0 = preview only) and publishes ~detections.
  void detectAndPublish(const std_msgs::Header& header, const cv::Mat& gray, const CameraModel& camera,
                        unsigned long call);
  /// Counts an image the running call (serial) could not use and reports the problem (throttled).
  void badImage(unsigned long serial, const std::string& problem);
  /// True when a frame no call needs should be processed for ~detections now (rate-bounded; image thread only).
  bool previewDue();
  /// Reports, once, images whose header frame_id differs from ~camera_frame; the diagnostics follow the frame
  /// (image thread only).
  void checkCameraFrame(const std::string& frame_id);
  bool registerPairCallback(tagloc_msgs::RegisterPair::Request& req, tagloc_msgs::RegisterPair::Response& res);
  void registerPair(const tagloc_msgs::RegisterPair::Request& req, tagloc_msgs::RegisterPair::Response& res);
  /// Runs one call of the collector until it ends (service thread; waits on frames_cv_).
  CollectOutcome collect(const PairRequest& request);
  /// Registers the frames of a call that collected enough of them; fills the response.
  void registerFrames(const CollectOutcome& outcome, tagloc_msgs::RegisterPair::Response& res);
  bool saveMapCallback(tagloc_msgs::SaveMap::Request& req, tagloc_msgs::SaveMap::Response& res);
  void saveMap(const tagloc_msgs::SaveMap::Request& req, tagloc_msgs::SaveMap::Response& res);
  bool resetCallback(std_srvs::Trigger::Request& req, std_srvs::Trigger::Response& res);
  void setLastCall(const std::string& message, bool ok);
  /// register_pair on a queue and thread of its own, save_map and reset on another (start(), last).
  void startServices();
  /// Diagnostics: the map (tags, edges, unconnected tags), the last call, the camera.
  void diagnose(diagnostic_updater::DiagnosticStatusWrapper& status);
  /// The IMU's and the pressure sensor's part of diagnose().
  void diagnoseSensors(diagnostic_updater::DiagnosticStatusWrapper& status);
  /// tf world_frame -> tag_<id> (one static broadcaster, one vector), ~markers and ~report from the registrar.
  void publishMap();
  void imuCallback(const sensor_msgs::ImuConstPtr& msg);
  void pressureCallback(const sensor_msgs::FluidPressureConstPtr& msg);
  /// The IMU's gravity and the camera's depth at an image (camera frame = its frame_id), what the sensors can give
  /// (image thread only; what they cannot is warned, throttled, and kept for the diagnostics).
  FrameAiding aidingAt(const std_msgs::Header& image);
  /// The IMU's down at the image, in its camera frame; none (*problem says why) without a sample or a mount.
  std::optional<GravityMeasurement> gravityAt(const std_msgs::Header& image, std::string* problem);
  /// Static tf target <- source, cached once found (the mounts are static); nothing (the reason in *why) otherwise.
  std::optional<Eigen::Isometry3d> mount(const std::string& target, const std::string& source, std::string* why);

  ros::NodeHandle nh_;
  ros::NodeHandle pnh_;
  std::string name_;
  RegistrationParams params_;  ///< read once in start(); map_path is re-read by save_map
  CollectorParams collector_params_;

  std::unique_ptr<Detector> detector_;
  std::unique_ptr<Registrar> registrar_;

  // Image thread only.
  CameraInfoCache camera_cache_;
  std::unique_ptr<RateLimiter> preview_;
  bool camera_frame_reported_ = false;
  std::optional<std::string> last_frame_id_;

  // Shared between the image thread and the service threads.
  std::mutex mutex_;
  std::condition_variable frames_cv_;
  std::unique_ptr<PairCollector> collector_;
  bool shutting_down_ = false;
  std::set<int> connected_;     ///< tags connected to the reference in the current map (~detections in_map)
  std::string frame_mismatch_;  ///< the camera frame report (diagnostics), empty while the frames agree
  std::string camera_problem_;  ///< camera_info problem of the last image (diagnostics), empty when fine
  std::string image_topic_;

  std::mutex map_mutex_;  ///< registrar_, last_call_, last_call_ok_, last_loop_

  std::unique_ptr<image_transport::ImageTransport> it_;
  image_transport::CameraSubscriber camera_sub_;
  /// register_pair waits on its own queue and thread, save_map and reset on another: a long call blocks neither.
  ros::CallbackQueue register_queue_, map_queue_;
  std::unique_ptr<QueueThread> register_thread_, map_thread_;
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

  // The vehicle's IMU and pressure sensor (only with ~imu_topic / ~pressure_topic).
  ros::Subscriber imu_sub_, pressure_sub_;
  std::unique_ptr<tf2_ros::Buffer> tf_buffer_;
  std::unique_ptr<tf2_ros::TransformListener> tf_listener_;
  std::mutex sensor_mutex_;  ///< attitudes_, depths_, imu_frame_, the counts
  AttitudeBuffer attitudes_;
  ScalarBuffer depths_;  ///< depth of base_frame's origin, metres
  std::string imu_frame_;
  unsigned long imu_messages_ = 0, imu_without_orientation_ = 0, pressure_messages_ = 0;
  // Image thread only, but read by the diagnostics under sensor_mutex_.
  std::map<std::pair<std::string, std::string>, Eigen::Isometry3d> mounts_;
  unsigned long aided_images_ = 0, unaided_images_ = 0;
  std::string aiding_problem_;  ///< why the last image got no gravity (or depth), empty when it did
};

}  // namespace tagloc
