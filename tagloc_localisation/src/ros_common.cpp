#include "tagloc_localisation/ros_common.h"

#include <ros/console.h>
#include <sensor_msgs/image_encodings.h>

#include <cstdlib>
#include <cstring>

#include "tagloc_localisation/se3.h"

namespace tagloc
{
QueueThread::QueueThread(ros::CallbackQueue* queue)
    : queue_(queue),
      thread_(
          [this]
          {
            while (!stop_)
            {
              queue_->callAvailable(ros::WallDuration(1.0));  // returns at once when a callback comes, or disabled
            }
          })
{
}

QueueThread::~QueueThread()
{
  stop_ = true;
  queue_->disable();  // wakes the wait
  thread_.join();
}

namespace
{
namespace enc = sensor_msgs::image_encodings;

/// Equal element by element, NaN equal to NaN (bitwise), so a camera_info with NaN equals itself.
template <class A, class B>
bool sameNumbers(const A& a, const B& b)
{
  if (a.size() != b.size())
  {
    return false;
  }
  for (std::size_t i = 0; i < a.size(); ++i)
  {
    if (!(a[i] == b[i]) && std::memcmp(&a[i], &b[i], sizeof(a[i])) != 0)
    {
      return false;
    }
  }
  return true;
}

bool sameCamera(const sensor_msgs::CameraInfo& a, const sensor_msgs::CameraInfo& b)
{
  return a.width == b.width && a.height == b.height && a.distortion_model == b.distortion_model &&
         sameNumbers(a.K, b.K) && sameNumbers(a.D, b.D);
}
}  // namespace

int bytesPerPixel(const std::string& encoding)
{
  if (encoding == enc::MONO8)
  {
    return 1;
  }
  if (encoding == enc::MONO16)
  {
    return 2;
  }
  if (encoding == enc::BGR8 || encoding == enc::RGB8)
  {
    return 3;
  }
  if (encoding == enc::BGRA8 || encoding == enc::RGBA8)
  {
    return 4;
  }
  return 0;
}

std::string supportedEncodings()
{
  return "mono8, mono16, bgr8, rgb8, bgra8, rgba8";
}

std::string checkImage(const sensor_msgs::Image& image)
{
  const int bpp = bytesPerPixel(image.encoding);
  if (bpp == 0)
  {
    return "image encoding '" + image.encoding + "' not supported (" + supportedEncodings() + ")";
  }
  if (image.width == 0 || image.height == 0)
  {
    return "empty image (" + std::to_string(image.width) + "x" + std::to_string(image.height) + ")";
  }
  if (image.width > kMaxImageSide || image.height > kMaxImageSide)
  {
    return "image " + std::to_string(image.width) + "x" + std::to_string(image.height) + " is larger than " +
           std::to_string(kMaxImageSide) + " px on a side";
  }
  const std::uint64_t row = static_cast<std::uint64_t>(image.width) * static_cast<std::uint64_t>(bpp);
  if (static_cast<std::uint64_t>(image.step) < row)
  {
    return "image step " + std::to_string(image.step) + " is smaller than width x " + std::to_string(bpp) + " bytes (" +
           std::to_string(row) + ")";
  }
  const std::uint64_t needed = static_cast<std::uint64_t>(image.height) * static_cast<std::uint64_t>(image.step);
  if (static_cast<std::uint64_t>(image.data.size()) < needed)
  {
    return "image data has " + std::to_string(image.data.size()) + " bytes, height x step needs " +
           std::to_string(needed);
  }
  return "";
}

cv_bridge::CvImageConstPtr toMono8(const sensor_msgs::ImageConstPtr& image, std::string* error)
{
  *error = checkImage(*image);
  if (!error->empty())
  {
    return nullptr;
  }
  try
  {
    // mono8 is shared (zero copy); every other supported encoding is converted (one copy).
    return image->encoding == enc::MONO8 ? cv_bridge::toCvShare(image) : cv_bridge::toCvShare(image, enc::MONO8);
  }
  catch (const std::exception& ex)  // cv_bridge::Exception, cv::Exception
  {
    *error = "image encoding '" + image->encoding + "' cannot be converted to mono8: " + ex.what();
  }
  return nullptr;
}

std::optional<CameraModel> cameraModelFromInfo(const sensor_msgs::CameraInfo& info, std::string* error)
{
  if (info.K[0] == 0.0)
  {
    *error =
        "camera_info K is all zero (uncalibrated camera): calibrate it (camera_calibration) and publish the "
        "calibration on camera_info";
    return std::nullopt;
  }
  if (info.width > kMaxImageSide || info.height > kMaxImageSide)
  {
    *error = "camera_info rejected: size " + std::to_string(info.width) + "x" + std::to_string(info.height) +
             " is larger than " + std::to_string(kMaxImageSide) + " px on a side";
    return std::nullopt;
  }
  std::string why;
  std::optional<CameraModel> camera =
      CameraModel::create(static_cast<int>(info.width), static_cast<int>(info.height),
                          std::vector<double>(info.K.begin(), info.K.end()), info.distortion_model, info.D, &why);
  if (!camera)
  {
    *error = "camera_info rejected: " + why;
  }
  return camera;
}

const CameraModel* CameraInfoCache::get(const sensor_msgs::CameraInfo& info, std::string* error, bool* changed)
{
  const bool same = info_ && sameCamera(*info_, info);
  if (changed)
  {
    *changed = !same;
  }
  if (!same)
  {
    info_ = info;
    error_.clear();
    camera_ = cameraModelFromInfo(info, &error_);
  }
  *error = error_;
  return camera_ ? &*camera_ : nullptr;
}

geometry_msgs::Pose toPoseMsg(const Eigen::Isometry3d& T)
{
  geometry_msgs::Pose p;
  p.position.x = T.translation().x();
  p.position.y = T.translation().y();
  p.position.z = T.translation().z();
  const Eigen::Quaterniond q = quaternionOf(T);
  p.orientation.x = q.x();
  p.orientation.y = q.y();
  p.orientation.z = q.z();
  p.orientation.w = q.w();
  return p;
}

geometry_msgs::TransformStamped toTransformMsg(const Eigen::Isometry3d& T_parent_child, const std::string& parent,
                                               const std::string& child, const ros::Time& stamp)
{
  geometry_msgs::TransformStamped t;
  t.header.stamp = stamp;
  t.header.frame_id = parent;
  t.child_frame_id = child;
  const geometry_msgs::Pose p = toPoseMsg(T_parent_child);
  t.transform.translation.x = p.position.x;
  t.transform.translation.y = p.position.y;
  t.transform.translation.z = p.position.z;
  t.transform.rotation = p.orientation;
  return t;
}

std::vector<geometry_msgs::TransformStamped> tagTransforms(const TagMap& map, const std::string& world_frame,
                                                           const ros::Time& stamp)
{
  std::vector<geometry_msgs::TransformStamped> transforms;
  transforms.reserve(map.tags.size());
  for (const auto& [id, tag] : map.tags)
  {
    transforms.push_back(toTransformMsg(tag.T_world_tag, world_frame, "tag_" + std::to_string(id), stamp));
  }
  return transforms;
}

tagloc_msgs::TagDetection toDetectionMsg(const Detection& detection, const TagObservation* obs, double size)
{
  tagloc_msgs::TagDetection d;
  d.id = detection.id;
  d.size = size;
  for (int k = 0; k < 4; ++k)
  {
    d.corners[k].x = detection.corners[k].x();
    d.corners[k].y = detection.corners[k].y();
  }
  d.decision_margin = detection.decision_margin;
  d.hamming = detection.hamming;
  if (obs)
  {
    d.pose = toPoseMsg(obs->T_cam_tag);
    d.reprojection_error = obs->reprojection_error;
    d.ambiguity_ratio = obs->ambiguity_ratio;
    d.distance = obs->distance;
    d.viewing_angle = obs->viewing_angle;
  }
  return d;
}

ParameterReader::ParameterReader(const ros::NodeHandle& pnh, const std::string& logger, const std::string& hint)
    : pnh_(pnh), logger_(logger), hint_(hint)
{
}

std::string ParameterReader::message(const std::string& name, const std::string& value, const std::string& why,
                                     const std::string& hint)
{
  return "parameter ~" + name + " = " + value + ": " + why + (hint.empty() ? "" : "; " + hint);
}

void ParameterReader::fail(const std::string& name, const std::string& value, const std::string& why)
{
  ROS_FATAL_STREAM_NAMED(logger_, message(name, value, why, hint_));
  ok_ = false;
}

std::string ParameterReader::rawValue(const std::string& name) const
{
  XmlRpc::XmlRpcValue raw;
  pnh_.getParam(name, raw);
  return raw.toXml();
}

std::string defaultMapPath()
{
  const char* home = std::getenv("HOME");
  return std::string(home ? home : ".") + "/.ros/tagloc_map.yaml";
}

std::string describeImage(const sensor_msgs::Image& image)
{
  std::ostringstream s;
  s << "'" << image.encoding << "' " << image.width << "x" << image.height << " step " << image.step << ", "
    << image.data.size() << " bytes, stamp " << image.header.stamp << " s, frame '" << image.header.frame_id << "'";
  return s.str();
}

bool attitudeSampleOf(const sensor_msgs::Imu& msg, AttitudeSample* sample, std::string* why)
{
  if (msg.orientation_covariance[0] == -1.0)
  {
    *why = "no orientation (orientation_covariance[0] == -1)";
    return false;
  }
  const Eigen::Quaterniond q(msg.orientation.w, msg.orientation.x, msg.orientation.y, msg.orientation.z);
  if (!q.coeffs().allFinite() || std::abs(q.norm() - 1.0) > 0.1)
  {
    *why = "orientation not a finite unit quaternion";
    return false;
  }
  sample->stamp = msg.header.stamp.toSec();
  sample->q_G_imu = q.normalized();
  return true;
}

}  // namespace tagloc
