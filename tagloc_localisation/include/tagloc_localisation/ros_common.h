/**
 * @file ros_common.h
 * @brief The ROS conversions both tagloc nodelets share (library tagloc_ros_common): image checks and the one
 * image -> mono8 policy, camera_info -> CameraModel (cached), TagDetection filling, pose and transform messages, the
 * static tag tf, typed parameter reading and the thread that serves a callback queue of the nodelet's own.
 *
 * Naming: T_a_b is the pose of frame b in frame a (H_b^a); lengths in metres, pixels in the OpenCV convention.
 */
#pragma once

#include <cv_bridge/cv_bridge.h>
#include <geometry_msgs/Pose.h>
#include <geometry_msgs/TransformStamped.h>
#include <ros/callback_queue.h>
#include <ros/node_handle.h>
#include <sensor_msgs/CameraInfo.h>
#include <sensor_msgs/Image.h>
#include <sensor_msgs/Imu.h>
#include <tagloc_msgs/TagDetection.h>

#include <Eigen/Geometry>
#include <atomic>
#include <cstdint>
#include <optional>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include "tagloc_localisation/attitude.h"
#include "tagloc_localisation/camera_model.h"
#include "tagloc_localisation/detector.h"
#include "tagloc_localisation/tag_map.h"
#include "tagloc_localisation/tag_pose.h"

namespace tagloc
{
/**
 * @brief One thread serving a callback queue, woken by its callbacks (and once a second): a ros::AsyncSpinner polls
 * its queue ten times a second, which an idle nodelet pays for (about 0.4 CPU-ms a second per thread here). Declare it
 * after the queue and after what its callbacks use: the destructor stops the thread (after the callback in progress)
 * and disables the queue.
 */
class QueueThread
{
public:
  explicit QueueThread(ros::CallbackQueue* queue);
  ~QueueThread();
  QueueThread(const QueueThread&) = delete;
  QueueThread& operator=(const QueueThread&) = delete;

private:
  ros::CallbackQueue* queue_;
  std::atomic<bool> stop_{false};
  std::thread thread_;
};

/// Largest image side accepted, pixels (larger images are refused with a clear error before any copy).
constexpr std::uint32_t kMaxImageSide = 16384;

/// Bytes per pixel of an encoding the nodelets accept (mono8 1, mono16 2, bgr8/rgb8 3, bgra8/rgba8 4), 0 = not one.
int bytesPerPixel(const std::string& encoding);

/// "mono8, mono16, bgr8, rgb8, bgra8, rgba8": the encodings accepted.
std::string supportedEncodings();

/**
 * @brief Why an image cannot be used, "" when it can: an encoding not in supportedEncodings(), a zero or larger than
 * kMaxImageSide width or height, a step smaller than width x bytes per pixel, or data shorter than height x step
 * (sizes computed in 64 bits, so no step can make them wrap).
 */
std::string checkImage(const sensor_msgs::Image& image);

/**
 * @brief The image as mono8: mono8 shared (zero copy), the other supported encodings converted (one copy; mono16
 * scaled as cv_bridge does). Checks the image first (checkImage).
 * @return nullptr and *error set when the image cannot be used.
 */
cv_bridge::CvImageConstPtr toMono8(const sensor_msgs::ImageConstPtr& image, std::string* error);

/**
 * @brief The camera model of a camera_info, or nothing and *error set: K[0] = 0 (uncalibrated camera) or what
 * CameraModel::create rejects (NaN, a zero size, an unknown distortion model...).
 */
std::optional<CameraModel> cameraModelFromInfo(const sensor_msgs::CameraInfo& info, std::string* error);

/// cameraModelFromInfo() of the last camera_info, recomputed only when the camera_info changes (NaN compares equal
/// to NaN here, so a camera_info with NaN is one camera_info, not a new one every frame).
class CameraInfoCache
{
public:
  /**
   * @param changed set to true when info differs from the previous one (the caller reports a problem once per
   * camera_info, not once per frame)
   * @return the model, or nullptr with *error set
   */
  const CameraModel* get(const sensor_msgs::CameraInfo& info, std::string* error, bool* changed = nullptr);

private:
  std::optional<sensor_msgs::CameraInfo> info_;
  std::optional<CameraModel> camera_;
  std::string error_;
};

/// geometry_msgs/Pose of T (quaternion with w >= 0).
geometry_msgs::Pose toPoseMsg(const Eigen::Isometry3d& T);

/// Transform child in parent (T = T_parent_child) at stamp.
geometry_msgs::TransformStamped toTransformMsg(const Eigen::Isometry3d& T_parent_child, const std::string& parent,
                                               const std::string& child, const ros::Time& stamp);

/// tf world_frame -> tag_<id> for every tag of map, stamped stamp (one vector for one static broadcaster).
std::vector<geometry_msgs::TransformStamped> tagTransforms(const TagMap& map, const std::string& world_frame,
                                                           const ros::Time& stamp);

/**
 * @brief A TagDetection message: id, size (metres), corners, decision margin, hamming and, with obs, the pose
 * H_tag^camera and its figures (without obs they stay zero, quaternion included). in_map and used are false.
 */
tagloc_msgs::TagDetection toDetectionMsg(const Detection& detection, const TagObservation* obs, double size);

/**
 * @brief Reads parameters from a private node handle: a parameter not set keeps its default; one of the wrong type
 * (e.g. a string for a double or an int; roscpp rounds a double given for an int) or rejected by the caller is
 * reported with ROS_FATAL on the nodelet's logger, naming it and its value, and makes ok() false.
 */
class ParameterReader
{
public:
  /// logger: the nodelet's name (as NODELET_FATAL uses); hint: appended to each message (what to fix).
  ParameterReader(const ros::NodeHandle& pnh, const std::string& logger, const std::string& hint);

  /// Reads name into *value when set (std::string, double, int or bool). @return false on a wrong type.
  template <class T>
  bool get(const std::string& name, T* value)
  {
    if (pnh_.hasParam(name) && !pnh_.getParam(name, *value))
    {
      fail(name, rawValue(name), std::string("wrong type (expected ") + typeName(*value) + ")");
      return false;
    }
    return true;
  }

  /// Reports a bad parameter (value as text, why it is bad).
  void fail(const std::string& name, const std::string& value, const std::string& why);

  /// False once any parameter was reported.
  bool ok() const
  {
    return ok_;
  }

  /// The message fail() logs (for tests and callers that report elsewhere).
  static std::string message(const std::string& name, const std::string& value, const std::string& why,
                             const std::string& hint);

private:
  std::string rawValue(const std::string& name) const;
  static const char* typeName(const std::string&)
  {
    return "a string";
  }
  static const char* typeName(double)
  {
    return "a number";
  }
  static const char* typeName(int)
  {
    return "an integer";
  }
  static const char* typeName(bool)
  {
    return "true or false";
  }

  ros::NodeHandle pnh_;
  std::string logger_;
  std::string hint_;
  bool ok_ = true;
};

/// The default map file of both nodelets: $HOME/.ros/tagloc_map.yaml (./.ros/tagloc_map.yaml without $HOME).
std::string defaultMapPath();

/// A short description of an image for error messages: "mono8 1280x720 step 1280, 921600 bytes, stamp 12.345 s,
/// frame 'camera'".
std::string describeImage(const sensor_msgs::Image& image);

/**
 * @brief The attitude of a sensor_msgs/Imu message for an AttitudeBuffer (stamp, orientation of its frame in the IMU's
 * gravity-aligned frame). False, with why, when the message has no orientation (orientation_covariance[0] == -1,
 * as sensor_msgs/Imu says) or it is not a finite, near-unit quaternion.
 */
bool attitudeSampleOf(const sensor_msgs::Imu& msg, AttitudeSample* sample, std::string* why);

}  // namespace tagloc
