#include "sim_messages.h"
#include <tf2_eigen/tf2_eigen.h>

#include "tagloc_localisation/se3.h"

namespace tagloc
{
namespace sim
{
sensor_msgs::CameraInfo cameraInfoOf(const Scene& scene)
{
  sensor_msgs::CameraInfo info;
  info.header.frame_id = kCameraFrame;
  info.width = scene.width;
  info.height = scene.height;
  info.distortion_model = scene.distortion_model.empty() ? "plumb_bob" : scene.distortion_model;
  info.D = scene.D;
  if (info.D.empty() && info.distortion_model == "plumb_bob")
  {
    info.D.assign(5, 0.0);
  }
  info.K = {scene.fx, 0.0, scene.cx, 0.0, scene.fy, scene.cy, 0.0, 0.0, 1.0};
  info.R = {1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0};
  info.P = {scene.fx, 0.0, scene.cx, 0.0, 0.0, scene.fy, scene.cy, 0.0, 0.0, 0.0, 1.0, 0.0};
  return info;
}

FrameMessages frameMessages(const Scene& scene, const sensor_msgs::CameraInfo& info, const cv::Mat& image, double stamp,
                            unsigned seq, const Eigen::Isometry3d& T_scene_cam, const std::vector<TagView>& views,
                            const PairState& pair)
{
  FrameMessages m;
  std_msgs::Header header;
  header.seq = seq;
  header.stamp = ros::Time(stamp);
  header.frame_id = kCameraFrame;

  m.image.header = header;
  m.image.height = image.rows;
  m.image.width = image.cols;
  m.image.encoding = "mono8";
  m.image.is_bigendian = 0;
  m.image.step = image.cols;
  m.image.data.resize(static_cast<std::size_t>(image.rows) * image.cols);
  for (int r = 0; r < image.rows; ++r)
  {
    std::copy(image.ptr<uint8_t>(r), image.ptr<uint8_t>(r) + image.cols, m.image.data.begin() + r * image.cols);
  }
  m.camera_info = info;
  m.camera_info.header = header;
  m.clock.clock = header.stamp;

  const Eigen::Isometry3d T_scene_base = T_scene_cam * invert(scene.T_base_cam);
  const Eigen::Isometry3d T_map_base = invert(scene.T_scene_map()) * T_scene_base;
  m.base_pose.header.seq = seq;
  m.base_pose.header.stamp = header.stamp;
  m.base_pose.header.frame_id = "map";
  m.base_pose.pose = tf2::toMsg(T_map_base);
  m.base_pose_scene.header = m.base_pose.header;
  m.base_pose_scene.header.frame_id = "scene";
  m.base_pose_scene.pose = tf2::toMsg(T_scene_base);

  m.truth_detections.header = header;
  for (const auto& v : views)
  {
    if (!v.fully_visible)
    {
      continue;
    }
    tagloc_msgs::TagDetection d;
    d.id = v.id;
    d.size = v.size;
    for (int k = 0; k < 4; ++k)
    {
      d.corners[k].x = v.corners[k].x();
      d.corners[k].y = v.corners[k].y();
      d.corners[k].z = 0.0;
    }
    d.decision_margin = 0.0;
    d.hamming = 0;
    d.pose = tf2::toMsg(v.T_cam_tag);
    d.reprojection_error = 0.0;
    d.ambiguity_ratio = 0.0;
    d.distance = v.distance;
    d.viewing_angle = v.viewing_angle;
    d.in_map = true;
    d.used = false;
    m.truth_detections.detections.push_back(d);
  }

  m.pair.header = m.base_pose.header;
  m.pair.header.frame_id = kCameraFrame;
  m.pair.parent_id = pair.parent;
  m.pair.child_id = pair.child;
  m.pair.settled = pair.settled;
  m.pair.dwell_remaining = pair.dwell_remaining;
  return m;
}

namespace
{
std_msgs::Header inertialHeader(double stamp, unsigned seq, const char* frame)
{
  std_msgs::Header header;
  header.seq = seq;
  header.stamp = ros::Time(stamp);
  header.frame_id = frame;
  return header;
}

void setDiagonal(boost::array<double, 9>* covariance, const Eigen::Vector3d& diagonal)
{
  covariance->fill(0.0);
  for (int i = 0; i < 3; ++i)
  {
    (*covariance)[4 * i] = diagonal[i];
  }
}

sensor_msgs::Imu imuOf(double stamp, unsigned seq, const Eigen::Quaterniond& q, const Eigen::Vector3d& w,
                       const Eigen::Vector3d& f)
{
  sensor_msgs::Imu m;
  m.header = inertialHeader(stamp, seq, kImuFrame);
  m.orientation = tf2::toMsg(q.normalized());
  m.angular_velocity.x = w.x();
  m.angular_velocity.y = w.y();
  m.angular_velocity.z = w.z();
  m.linear_acceleration.x = f.x();
  m.linear_acceleration.y = f.y();
  m.linear_acceleration.z = f.z();
  return m;
}
}  // namespace

sensor_msgs::Imu imuMessage(const ImuSample& sample, const InertialCovariances& cov, unsigned seq)
{
  sensor_msgs::Imu m = imuOf(sample.stamp, seq, sample.q_G_imu, sample.angular_velocity, sample.linear_acceleration);
  setDiagonal(&m.orientation_covariance, cov.orientation);
  setDiagonal(&m.angular_velocity_covariance, cov.angular_velocity);
  setDiagonal(&m.linear_acceleration_covariance, cov.linear_acceleration);
  return m;
}

sensor_msgs::Imu imuTruthMessage(const ImuTruth& truth, unsigned seq)
{
  sensor_msgs::Imu m = imuOf(truth.stamp, seq, truth.q_scene_imu, truth.angular_velocity, truth.linear_acceleration);
  setDiagonal(&m.orientation_covariance, Eigen::Vector3d::Zero());
  setDiagonal(&m.angular_velocity_covariance, Eigen::Vector3d::Zero());
  setDiagonal(&m.linear_acceleration_covariance, Eigen::Vector3d::Zero());
  return m;
}

sensor_msgs::FluidPressure pressureMessage(const PressureSample& sample, const InertialCovariances& cov, unsigned seq)
{
  sensor_msgs::FluidPressure m;
  m.header = inertialHeader(sample.stamp, seq, kBaseFrame);
  m.fluid_pressure = sample.fluid_pressure;
  m.variance = cov.fluid_pressure;
  return m;
}

}  // namespace sim
}  // namespace tagloc
