// gtests of the ROS helpers shared by the nodelets (no ROS master needed: messages are plain structs).
#include <gtest/gtest.h>

#include <sensor_msgs/image_encodings.h>

#include <boost/make_shared.hpp>

#include <cmath>
#include <cstdlib>
#include <limits>

#include "tagloc_localisation/ros_common.h"
#include "tagloc_localisation/se3.h"

namespace tagloc
{
namespace
{
sensor_msgs::ImagePtr image(const std::string& encoding, std::uint32_t width, std::uint32_t height, std::uint32_t step,
                            std::size_t bytes, std::uint8_t fill = 0)
{
  auto m = boost::make_shared<sensor_msgs::Image>();
  m->encoding = encoding;
  m->width = width;
  m->height = height;
  m->step = step;
  m->data.assign(bytes, fill);
  return m;
}

bool contains(const std::string& text, const std::string& part)
{
  return text.find(part) != std::string::npos;
}

TEST(RosCommon, BytesPerPixelOfEachSupportedEncoding)
{
  EXPECT_EQ(bytesPerPixel("mono8"), 1);
  EXPECT_EQ(bytesPerPixel("mono16"), 2);
  EXPECT_EQ(bytesPerPixel("bgr8"), 3);
  EXPECT_EQ(bytesPerPixel("rgb8"), 3);
  EXPECT_EQ(bytesPerPixel("bgra8"), 4);
  EXPECT_EQ(bytesPerPixel("rgba8"), 4);
  EXPECT_EQ(bytesPerPixel("bayer_rggb8"), 0);
  EXPECT_EQ(bytesPerPixel("32FC1"), 0);
  EXPECT_EQ(bytesPerPixel(""), 0);
}

TEST(RosCommon, AGoodImageOfEachEncodingPassesAndBecomesMono8)
{
  for (const std::string e : {"mono8", "mono16", "bgr8", "rgb8", "bgra8", "rgba8"})
  {
    const std::uint32_t w = 64, h = 48, step = w * bytesPerPixel(e) + 8;  // rows padded
    const auto m = image(e, w, h, step, std::size_t{h} * step, 200);
    EXPECT_EQ(checkImage(*m), "") << e;
    std::string error;
    const cv_bridge::CvImageConstPtr gray = toMono8(m, &error);
    ASSERT_TRUE(gray) << e << ": " << error;
    EXPECT_EQ(gray->image.type(), CV_8UC1) << e;
    EXPECT_EQ(gray->image.cols, static_cast<int>(w));
    EXPECT_EQ(gray->image.rows, static_cast<int>(h));
    if (e != "mono16")  // 16-bit values are scaled; 8-bit gray stays 200
    {
      EXPECT_EQ(gray->image.at<std::uint8_t>(47, 63), 200) << e;
    }
  }
}

TEST(RosCommon, Mono8IsSharedNotCopied)
{
  const auto m = image("mono8", 32, 16, 32, 32 * 16, 7);
  std::string error;
  const auto gray = toMono8(m, &error);
  ASSERT_TRUE(gray) << error;
  EXPECT_EQ(gray->image.data, m->data.data());
}

TEST(RosCommon, StepThatWrapsThirtyTwoBitsIsRefused)
{
  // 720 x 268436736 = 2^32 * 45 + 921600 wraps a 32-bit product to the real data size of 1280x720.
  const std::uint32_t step = 268436736;
  ASSERT_EQ(static_cast<std::uint32_t>(720u * step), 921600u);
  const auto m = image("mono8", 1280, 720, step, 921600);
  const std::string error = checkImage(*m);
  EXPECT_TRUE(contains(error, "921600 bytes")) << error;
  EXPECT_TRUE(contains(error, "193274449920")) << error;  // 720 x step in 64 bits
  std::string why;
  EXPECT_FALSE(toMono8(m, &why));
  EXPECT_EQ(why, error);
}

TEST(RosCommon, HostileSizesAreRefusedWithAClearError)
{
  EXPECT_TRUE(contains(checkImage(*image("mono8", 64, 48, 63, 64 * 48)), "step 63 is smaller than width x 1"));
  EXPECT_TRUE(contains(checkImage(*image("bgr8", 64, 48, 64, 64 * 48)), "smaller than width x 3 bytes (192)"));
  EXPECT_TRUE(contains(checkImage(*image("mono8", 0, 0, 0, 0)), "empty image (0x0)"));
  EXPECT_TRUE(contains(checkImage(*image("mono8", 64, 0, 64, 0)), "empty image"));
  EXPECT_TRUE(contains(checkImage(*image("mono8", 64, 48, 64, 64 * 48 - 1)), "3071 bytes, height x step needs 3072"));
  EXPECT_TRUE(contains(checkImage(*image("mono8", 20000, 2, 20000, 40000)), "larger than 16384"));
  EXPECT_TRUE(contains(checkImage(*image("yuv422", 64, 48, 128, 128 * 48)), "'yuv422' not supported"));
  // A step of 2^32 - 1 on a one-row image: the product must not wrap either.
  EXPECT_TRUE(contains(checkImage(*image("mono8", 64, 2, 0xffffffffu, 128)), "height x step needs 8589934590"));
}

TEST(RosCommon, LargeConsistentImageIsAccepted)
{
  const auto m = image("mono8", 8000, 8000, 8000, std::size_t{8000} * 8000);
  EXPECT_EQ(checkImage(*m), "");
}

TEST(RosCommon, DescribeImageNamesWhatCameIn)
{
  auto m = image("mono8", 1280, 720, 268436736, 921600);
  m->header.frame_id = "cam";
  const std::string d = describeImage(*m);
  EXPECT_TRUE(contains(d, "'mono8' 1280x720 step 268436736, 921600 bytes")) << d;
  EXPECT_TRUE(contains(d, "frame 'cam'")) << d;
}

sensor_msgs::CameraInfo info(double fx)
{
  sensor_msgs::CameraInfo i;
  i.width = 640;
  i.height = 480;
  i.distortion_model = "plumb_bob";
  i.D = {0.0, 0.0, 0.0, 0.0, 0.0};
  i.K = {fx, 0.0, 320.0, 0.0, fx, 240.0, 0.0, 0.0, 1.0};
  return i;
}

TEST(RosCommon, CameraInfoBecomesTheCameraModel)
{
  std::string error;
  const auto camera = cameraModelFromInfo(info(500.0), &error);
  ASSERT_TRUE(camera) << error;
  EXPECT_EQ(camera->width(), 640);
  EXPECT_DOUBLE_EQ(camera->fx(), 500.0);
  EXPECT_DOUBLE_EQ(camera->cy(), 240.0);
  EXPECT_FALSE(cameraModelFromInfo(info(0.0), &error));
  EXPECT_TRUE(contains(error, "K is all zero (uncalibrated camera)")) << error;
  sensor_msgs::CameraInfo huge = info(500.0);
  huge.width = 100000;
  EXPECT_FALSE(cameraModelFromInfo(huge, &error));
  EXPECT_TRUE(contains(error, "larger than")) << error;
}

TEST(RosCommon, CameraInfoWithNaNIsOneChangeNotOnePerFrame)
{
  CameraInfoCache cache;
  sensor_msgs::CameraInfo bad = info(500.0);
  bad.K[2] = std::numeric_limits<double>::quiet_NaN();
  std::string error;
  bool changed = false;
  EXPECT_EQ(cache.get(bad, &error, &changed), nullptr);
  EXPECT_TRUE(changed);
  EXPECT_TRUE(contains(error, "camera_info rejected")) << error;
  for (int frame = 0; frame < 5; ++frame)
  {
    error.clear();
    EXPECT_EQ(cache.get(bad, &error, &changed), nullptr);
    EXPECT_FALSE(changed) << "frame " << frame;
    EXPECT_TRUE(contains(error, "camera_info rejected")) << error;
  }
  // A good camera_info afterwards is a change, and is cached.
  const CameraModel* good = cache.get(info(500.0), &error, &changed);
  ASSERT_NE(good, nullptr);
  EXPECT_TRUE(changed);
  EXPECT_EQ(error, "");
  EXPECT_EQ(cache.get(info(500.0), &error, &changed), good);
  EXPECT_FALSE(changed);
  EXPECT_NE(cache.get(info(600.0), &error, &changed), nullptr);
  EXPECT_TRUE(changed);
}

TEST(RosCommon, PoseAndTransformMessagesRoundTrip)
{
  const Eigen::Isometry3d T =
      fromTranslationQuaternion(Eigen::Vector3d(1.0, -2.0, 0.5), Eigen::Quaterniond(-0.5, 0.5, -0.5, 0.5));
  const geometry_msgs::Pose p = toPoseMsg(T);
  EXPECT_DOUBLE_EQ(p.position.y, -2.0);
  EXPECT_GE(p.orientation.w, 0.0);  // w >= 0 convention
  const Eigen::Isometry3d back =
      fromTranslationQuaternion(Eigen::Vector3d(p.position.x, p.position.y, p.position.z),
                                Eigen::Quaterniond(p.orientation.w, p.orientation.x, p.orientation.y, p.orientation.z));
  EXPECT_TRUE(back.isApprox(T, 1e-12));
  const auto t = toTransformMsg(T, "map", "tag_3", ros::Time(12, 5));
  EXPECT_EQ(t.header.frame_id, "map");
  EXPECT_EQ(t.child_frame_id, "tag_3");
  EXPECT_EQ(t.header.stamp, ros::Time(12, 5));
  EXPECT_DOUBLE_EQ(t.transform.translation.z, 0.5);
  EXPECT_DOUBLE_EQ(t.transform.rotation.x, p.orientation.x);
}

TEST(RosCommon, TagTransformsOneForEveryTag)
{
  TagMap map;
  map.tags[0].T_world_tag = Eigen::Isometry3d::Identity();
  map.tags[7].T_world_tag = Eigen::Isometry3d(Eigen::Translation3d(0.0, 1.5, 0.0));
  const auto transforms = tagTransforms(map, "world", ros::Time(3.0));
  ASSERT_EQ(transforms.size(), 2u);
  EXPECT_EQ(transforms[1].child_frame_id, "tag_7");
  EXPECT_EQ(transforms[1].header.frame_id, "world");
  EXPECT_DOUBLE_EQ(transforms[1].transform.translation.y, 1.5);
}

TEST(RosCommon, DetectionMessageCarriesThePoseOnlyWithAnObservation)
{
  Detection det;
  det.id = 5;
  det.hamming = 1;
  det.decision_margin = 42.0;
  for (int k = 0; k < 4; ++k)
  {
    det.corners[k] = Eigen::Vector2d(10.0 * k, 20.0 + k);
  }
  const auto bare = toDetectionMsg(det, nullptr, 0.3);
  EXPECT_EQ(bare.id, 5);
  EXPECT_DOUBLE_EQ(bare.size, 0.3);
  EXPECT_DOUBLE_EQ(bare.corners[3].x, 30.0);
  EXPECT_DOUBLE_EQ(bare.corners[2].y, 22.0);
  EXPECT_EQ(bare.hamming, 1);
  EXPECT_DOUBLE_EQ(bare.decision_margin, 42.0);
  EXPECT_DOUBLE_EQ(bare.pose.orientation.w, 0.0);  // no pose: all zero
  EXPECT_FALSE(bare.in_map);
  EXPECT_FALSE(bare.used);
  TagObservation obs;
  obs.T_cam_tag = Eigen::Isometry3d(Eigen::Translation3d(0.0, 0.0, 2.0));
  obs.reprojection_error = 0.4;
  obs.ambiguity_ratio = 0.5;
  obs.distance = 2.0;
  obs.viewing_angle = 0.1;
  const auto full = toDetectionMsg(det, &obs, 0.3);
  EXPECT_DOUBLE_EQ(full.pose.position.z, 2.0);
  EXPECT_DOUBLE_EQ(full.pose.orientation.w, 1.0);
  EXPECT_DOUBLE_EQ(full.reprojection_error, 0.4);
  EXPECT_DOUBLE_EQ(full.ambiguity_ratio, 0.5);
  EXPECT_DOUBLE_EQ(full.distance, 2.0);
  EXPECT_DOUBLE_EQ(full.viewing_angle, 0.1);
}

TEST(RosCommon, DefaultMapPathIsInHome)
{
  const char* home = std::getenv("HOME");
  const std::string saved = home ? home : "";
  ::setenv("HOME", "/tmp/tagloc_home", 1);
  EXPECT_EQ(defaultMapPath(), "/tmp/tagloc_home/.ros/tagloc_map.yaml");
  ::unsetenv("HOME");
  EXPECT_EQ(defaultMapPath(), "./.ros/tagloc_map.yaml");
  if (home)
  {
    ::setenv("HOME", saved.c_str(), 1);
  }
}

TEST(RosCommon, ParameterMessageNamesTheParameterTheValueAndTheFix)
{
  EXPECT_EQ(
      ParameterReader::message("tag_size", "<value>big</value>", "wrong type (expected a number)", "fix config/x.yaml"),
      "parameter ~tag_size = <value>big</value>: wrong type (expected a number); fix config/x.yaml");
}

}  // namespace
}  // namespace tagloc

int main(int argc, char** argv)
{
  testing::InitGoogleTest(&argc, argv);
  return RUN_ALL_TESTS();
}
