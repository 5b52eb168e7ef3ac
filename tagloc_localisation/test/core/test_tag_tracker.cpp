// mapTagsInView: which map tags a camera pose sees wholly (the test for an image that gave no pose).
#include <gtest/gtest.h>

#include <random>

#include "tagloc_localisation/se3.h"
#include "tagloc_localisation/tag_tracker.h"

namespace tagloc
{
namespace
{
CameraModel camera(const std::vector<double>& distortion)
{
  std::string error;
  const std::vector<double> K{523.9, 0, 643.8, 0, 523.9, 340.1, 0, 0, 1};
  auto cam = CameraModel::create(1280, 720, K, "plumb_bob", distortion, &error);
  EXPECT_TRUE(cam.has_value()) << error;
  return *cam;
}

/// One 0.2 m tag at T_cam_tag (the camera at the world's origin, optical axes).
TagMap oneTag(const Eigen::Isometry3d& T_cam_tag, double size = 0.2)
{
  TagMap map;
  MapTag tag;
  tag.id = 3;
  tag.size = size;
  tag.T_world_tag = T_cam_tag;
  map.tags[3] = tag;
  return map;
}

/// A tag facing the camera (its z towards it) at p in the camera frame, turned by yaw about its vertical axis.
Eigen::Isometry3d facing(const Eigen::Vector3d& p, double yaw = 0.0)
{
  Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
  T.linear() = rotationFromRollPitchYaw(M_PI, 0.0, 0.0) * Eigen::AngleAxisd(yaw, Eigen::Vector3d::UnitY()).matrix();
  T.translation() = p;
  return T;
}
}  // namespace

TEST(MapTagsInView, CountsTheTagsWhollyInTheImageFacingTheCamera)
{
  const CameraModel cam = camera({0, 0, 0, 0, 0});
  const Eigen::Isometry3d origin = Eigen::Isometry3d::Identity();
  EXPECT_EQ(mapTagsInView(oneTag(facing({0.0, 0.0, 2.0})), cam, origin, 8.0), 1);
  // half out at the right edge (1.13-1.33 m across at 1 m: the image ends at 1.21)
  EXPECT_EQ(mapTagsInView(oneTag(facing({1.23, 0.0, 1.0})), cam, origin, 8.0), 0);
  EXPECT_EQ(mapTagsInView(oneTag(facing({0.0, 0.0, -2.0})), cam, origin, 8.0), 0);       // behind the camera
  EXPECT_EQ(mapTagsInView(oneTag(facing({0.0, 0.0, 2.0}, M_PI)), cam, origin, 8.0), 0);  // its back
  EXPECT_EQ(mapTagsInView(oneTag(facing({0.0, 0.0, 2.0}), 0.01), cam, origin, 8.0), 0);  // 2.6 px at 2 m
  EXPECT_EQ(mapTagsInView(oneTag(facing({0.0, 0.0, 2.0}), 0.01), cam, origin, 2.0), 1);
  // the camera moved: the world's tag is seen from the camera's pose
  Eigen::Isometry3d moved = Eigen::Isometry3d::Identity();
  moved.translation() = Eigen::Vector3d(3.0, 0.0, 0.0);
  EXPECT_EQ(mapTagsInView(oneTag(facing({0.0, 0.0, 2.0})), cam, moved, 8.0), 0);
  EXPECT_EQ(mapTagsInView(oneTag(facing({3.0, 0.0, 2.0})), cam, moved, 8.0), 1);
}

TEST(MapTagsInView, AStrongLensDoesNotFoldATagBehindTheFieldOfViewIntoTheImage)
{
  // k1 > 0 grows the radius without bound, k1 < 0 with k2 = 0 folds it back beyond r = 1/sqrt(-3 k1): at r = 2.5
  // (68 deg off the axis) this lens puts a point near the image centre
  const CameraModel cam = camera({-0.2, 0, 0, 0, 0});
  const Eigen::Isometry3d origin = Eigen::Isometry3d::Identity();
  EXPECT_EQ(mapTagsInView(oneTag(facing({2.5, 0.0, 1.0}, -1.2)), cam, origin, 8.0), 0);
  EXPECT_EQ(mapTagsInView(oneTag(facing({0.3, 0.0, 1.5})), cam, origin, 8.0), 1);
}

}  // namespace tagloc
