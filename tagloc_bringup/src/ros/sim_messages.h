/**
 * @file sim_messages.h
 * @brief ROS messages of the synthetic camera, shared by the bag writer and the live publisher.
 *
 * Per frame (all stamped with the frame's time, the middle of the exposure): /camera/image_raw (mono8),
 * /camera/camera_info, /ground_truth/base_pose (base_link in `map` = the reference tag's frame),
 * /ground_truth/base_pose_scene (base_link in `scene`), /ground_truth/detections (exact projected corners and
 * T_cam_tag of every fully visible tag) and, in the registration sequence, /sim/pair_in_view.
 * The simulated vehicle sensors (tagloc_bringup/inertial.h), at their own rates: /imu/data (sensor_msgs/Imu, frame
 * imu_link), /pressure (sensor_msgs/FluidPressure, frame base_link) and /ground_truth/imu (the exact Imu values).
 */
#pragma once

#include <geometry_msgs/PoseStamped.h>
#include <rosgraph_msgs/Clock.h>
#include <sensor_msgs/CameraInfo.h>
#include <sensor_msgs/FluidPressure.h>
#include <sensor_msgs/Image.h>
#include <sensor_msgs/Imu.h>
#include <tagloc_msgs/PairInView.h>
#include <tagloc_msgs/TagDetectionArray.h>

#include <opencv2/core.hpp>
#include <string>
#include <vector>

#include "tagloc_bringup/inertial.h"
#include "tagloc_bringup/scene.h"
#include "tagloc_bringup/trajectory.h"

namespace tagloc
{
namespace sim
{
constexpr const char* kCameraFrame = "camera_optical_frame";
constexpr const char* kTopicImage = "/camera/image_raw";
constexpr const char* kTopicCameraInfo = "/camera/camera_info";
constexpr const char* kTopicClock = "/clock";
constexpr const char* kTopicPairInView = "/sim/pair_in_view";
constexpr const char* kTopicBasePose = "/ground_truth/base_pose";
constexpr const char* kTopicBasePoseScene = "/ground_truth/base_pose_scene";
constexpr const char* kTopicTruthDetections = "/ground_truth/detections";
constexpr const char* kImuFrame = "imu_link";    ///< header frame of the Imu messages (child of the imu mount)
constexpr const char* kBaseFrame = "base_link";  ///< header frame of the FluidPressure messages (the sensor's place)
/// sensor_msgs/Imu: orientation q_G_imu (G gravity-aligned, z up, yaw arbitrary and drifting), angular velocity and
/// specific force in imu_link, with bias and noise; diagonal covariances (white noise only; see inertial.h).
constexpr const char* kTopicImu = "/imu/data";
/// sensor_msgs/FluidPressure: absolute pressure at the base_link origin, Pa, with offset and noise; variance Pa^2.
constexpr const char* kTopicPressure = "/pressure";
/// sensor_msgs/Imu without errors: orientation of imu_link in the scene frame (gravity-aligned, the scene's yaw),
/// exact angular velocity and specific force in imu_link; covariances zero (exact).
constexpr const char* kTopicImuTruth = "/ground_truth/imu";

/// The localisation sequence starts this long after the registration sequence (stamps start_time + 1000 s + t), so
/// that both bags play in one ROS graph one after the other (demo.launch, the pipeline test) without ROS time
/// jumping back (which clears tf buffers). The live node uses the same stamps with ~publish_clock.
constexpr double kLocalisationStartOffset = 1000.0;

/// Everything published for one frame.
struct FrameMessages
{
  sensor_msgs::Image image;
  sensor_msgs::CameraInfo camera_info;
  rosgraph_msgs::Clock clock;
  geometry_msgs::PoseStamped base_pose;        ///< frame `map`
  geometry_msgs::PoseStamped base_pose_scene;  ///< frame `scene`
  tagloc_msgs::TagDetectionArray truth_detections;
  tagloc_msgs::PairInView pair;
};

sensor_msgs::CameraInfo cameraInfoOf(const Scene& scene);

/**
 * @brief Builds the messages of one frame.
 * @param T_scene_cam the camera pose at the stamp (the middle of the exposure)
 * @param views tagViews() at that pose
 */
FrameMessages frameMessages(const Scene& scene, const sensor_msgs::CameraInfo& info, const cv::Mat& image, double stamp,
                            unsigned seq, const Eigen::Isometry3d& T_scene_cam, const std::vector<TagView>& views,
                            const PairState& pair);

/// /imu/data message of a sample (stamp = the sample's, frame imu_link, covariances diagonal from `cov`).
sensor_msgs::Imu imuMessage(const ImuSample& sample, const InertialCovariances& cov, unsigned seq);

/// /ground_truth/imu message of the sample's exact values (orientation q_scene_imu, covariances zero).
sensor_msgs::Imu imuTruthMessage(const ImuTruth& truth, unsigned seq);

/// /pressure message of a sample (frame base_link, variance from `cov`).
sensor_msgs::FluidPressure pressureMessage(const PressureSample& sample, const InertialCovariances& cov, unsigned seq);

}  // namespace sim
}  // namespace tagloc
