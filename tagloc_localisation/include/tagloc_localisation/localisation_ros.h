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
#include <sensor_msgs/FluidPressure.h>
#include <sensor_msgs/Image.h>
#include <sensor_msgs/Imu.h>
#include <std_srvs/Trigger.h>
#include <tf2_ros/buffer.h>
#include <tf2_ros/static_transform_broadcaster.h>
#include <tf2_ros/transform_broadcaster.h>
#include <tf2_ros/transform_listener.h>

#include <cv_bridge/cv_bridge.h>
#include <nav_msgs/Path.h>
#include <chrono>
#include <map>
#include <memory>
#include <mutex>
#include <string>

#include "tagloc_localisation/localisation_params.h"
#include "tagloc_localisation/localisation_pipeline.h"
#include "tagloc_localisation/ros_common.h"

namespace tagloc
{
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

  /// Stops the pipeline's search thread first (its results are published through this object).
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
  /// The messages of one image and its grey view (shared with the image message when mono8), kept with the frame.
  struct Messages
  {
    sensor_msgs::ImageConstPtr image;
    sensor_msgs::CameraInfoConstPtr info;
    cv_bridge::CvImageConstPtr gray;
  };

  bool readParameters();
  void startTf();
  void advertise();
  void loadFirstMap();
  void startDiagnostics();
  /// Loads path into the pipeline and, when it loaded, broadcasts its tags' static tf.
  bool loadMap(const std::string& path, std::string* message);
  /// The subscriber's callback: a frame for the pipeline, with every exception caught and reported (frame dropped).
  void imageCallback(const sensor_msgs::ImageConstPtr& image, const sensor_msgs::CameraInfoConstPtr& info);
  /// Checks the camera, the size and the encoding and makes the frame; nullptr (reported) when it is unusable.
  std::shared_ptr<const PipelineFrame> makeFrame(const sensor_msgs::ImageConstPtr& image,
                                                 const sensor_msgs::CameraInfoConstPtr& info);
  /// The pipeline's sink: ~detections, ~pose, tf, the path (called with the pipeline's lock held).
  void publish(const PipelineResult& result);
  /// For an image without a pose of its own: the odometry's prediction at its stamp when poseWithoutImagePose
  /// (odometry_filter.h) takes it (~predicted_pose_max_sigma), else nothing.
  std::optional<PoseEstimate> predictedPose(const PipelineFrame& frame);
  bool mountOf(const PipelineFrame& frame, Eigen::Isometry3d* T_base_cam, std::string* error);
  /// ~imu_topic's messages into imu_buffer_ (refused ones reported, throttled) and, with ~odometry, into the
  /// odometry filter, publishing ~odometry.
  void imuCallback(const sensor_msgs::ImuConstPtr& msg);
  /// The IMU's rates into the odometry filter and ~odometry (and its tf) out (imu callback only).
  void odometryStep(const sensor_msgs::Imu& msg, const std::optional<Eigen::Vector3d>& down_imu);
  /// ~pressure_topic's messages: depths into the odometry filter.
  void pressureCallback(const sensor_msgs::FluidPressureConstPtr& msg);
  void publishOdometry(const OdometryEstimate& estimate);
  /// The static tf base_frame <- frame (cached per frame; imu and pressure callbacks); false when not (yet) known.
  bool sensorMount(const std::string& frame, Eigen::Isometry3d* T_base_frame);
  /// The IMU's attitude at an image's stamp with the camera <- IMU rotation (tf, cached per camera frame); none when
  /// there is no IMU, no sample near the stamp or no tf (reported, throttled).
  std::optional<ImuAttitude> imuAttitudeAt(const std_msgs::Header& image);
  void publishDetections(const std_msgs::Header& header, const PipelineResult& result);
  void publishPose(const std_msgs::Header& header, const PoseEstimate& estimate);
  void publishTf(const Eigen::Isometry3d& T_world_base, const ros::Time& stamp);
  /// ~path when it changed and the last one is 1 / ~path_publish_rate old; when not yet due, path_tail_timer_ is
  /// started (from the pose sink, and that timer).
  void publishPathIfDue();
  bool reloadMap(std_srvs::Trigger::Request& req, std_srvs::Trigger::Response& res);
  void diagnose(diagnostic_updater::DiagnosticStatusWrapper& stat);
  /// The IMU's, the pressure sensor's and the odometry's part of diagnose().
  void diagnoseAiding(diagnostic_updater::DiagnosticStatusWrapper& stat, const PipelineCounters& c);

  ros::NodeHandle nh_, pnh_;
  std::string name_;
  bool ok_ = false;
  LocalisationParams params_;

  // Image callback only (roscpp runs one subscription's callbacks one at a time).
  CameraInfoCache camera_cache_;               ///< the camera of the last camera_info
  std::shared_ptr<const CameraModel> camera_;  ///< a copy of camera_cache_'s, shared with the frames using it
  bool warned_frame_ = false;

  std::map<std::string, Eigen::Matrix3d> imu_mounts_;  ///< R_cam_imu per camera frame (image callback only)

  std::mutex imu_mutex_;  ///< guards what follows (the IMU's callback adds, the image callback reads)
  AttitudeBuffer imu_buffer_;
  std::string imu_frame_;  ///< the frame_id of the last Imu message
  unsigned long imu_messages_ = 0, imu_refused_ = 0;
  ros::Subscriber imu_sub_;

  // ~odometry (only with ~imu_topic and ~odometry).
  std::mutex odometry_mutex_;  ///< guards what follows (IMU and pressure callbacks, the pipeline's sink, diagnostics)
  OdometryFilter odometry_;
  bool odometry_running_ = false;   ///< the filter published its last estimate
  double odometry_stamp_ = -1e300;  ///< stamp of the last ~odometry message
  unsigned long imu_without_rates_ = 0, pressure_messages_ = 0, pressure_refused_ = 0;
  std::map<std::string, Eigen::Isometry3d> sensor_mounts_;  ///< base <- frame (guarded by odometry_mutex_)
  std::optional<TagMap> odometry_map_;                      ///< the map in use, for the tags a prediction puts in view
  unsigned long predicted_poses_ = 0;  ///< ~pose messages that are the odometry's prediction (no pose of their own)
  ros::Subscriber pressure_sub_;
  ros::Publisher odometry_pub_;

  std::mutex path_mutex_;  ///< guards path_, path_published_ and path_tail_timer_'s start and stop
  PoseHistory<geometry_msgs::PoseStamped> path_;
  std::chrono::steady_clock::time_point path_published_{};
  ros::SteadyTimer path_tail_timer_;

  tf2_ros::Buffer tf_buffer_;
  // tf messages on a queue of their own, served by one thread that waits for them (QueueThread): on the nodelet's
  // queue, the Noetic generation's roscpp (1.15) delivers the /tf_static of another node only
  // partly to a manager that also publishes /tf_static (the camera mount never arrived). Declared in the order that
  // stops the thread first.
  ros::CallbackQueue tf_queue_;
  std::unique_ptr<tf2_ros::TransformListener> tf_listener_;
  std::unique_ptr<QueueThread> tf_thread_;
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

  /// The per-image work (declared last: destroyed first, with its search thread, before what its sink touches).
  std::unique_ptr<LocalisationPipeline> pipeline_;
};

}  // namespace tagloc
