#include <gtest/gtest.h>

#include <random>

#include "tagloc_localisation/se3.h"
#include "tagloc_localisation/vehicle_pose.h"

TEST(VehiclePose, Eq5RecoversTheVehicle)
{
  std::mt19937 rng(31);
  std::uniform_real_distribution<double> u(-3, 3), a(-M_PI, M_PI);
  const Eigen::Isometry3d T_base_cam = tagloc::fromXyzYawPitchRoll(0.2, 0.0, -0.1, -M_PI / 2, 0, -M_PI / 2);
  for (int i = 0; i < 100; ++i)
  {
    const Eigen::Isometry3d T_world_base = tagloc::fromXyzYawPitchRoll(u(rng), u(rng), u(rng), a(rng), 0.3, -0.2);
    const Eigen::Isometry3d T_world_tag = tagloc::fromXyzYawPitchRoll(u(rng), u(rng), u(rng), a(rng), a(rng), 0.5);
    const Eigen::Isometry3d T_cam_tag = tagloc::invert(T_world_base * T_base_cam) * T_world_tag;
    const Eigen::Isometry3d est = tagloc::vehiclePoseFromTag(T_world_tag, T_cam_tag, T_base_cam);
    EXPECT_LT((est.translation() - T_world_base.translation()).norm(), 1e-9);
    EXPECT_LT(tagloc::rotationDistance(est, T_world_base), 1e-9);
  }
}

TEST(VehiclePose, Eq5HandChecked)
{
  // Tag at the world origin facing +x (its z along world x); camera 2 m out along world x, looking back at it,
  // mounted with the default optical mount on a vehicle whose x points at the tag (-world x).
  Eigen::Isometry3d T_world_tag = Eigen::Isometry3d::Identity();
  T_world_tag.linear() << 0, 0, 1, 1, 0, 0, 0, 1, 0;  // tag x = world y, tag y = world z, tag z = world x
  const Eigen::Isometry3d T_base_cam = tagloc::fromXyzYawPitchRoll(0, 0, 0, -M_PI / 2, 0, -M_PI / 2);
  // In the camera: the tag is 2 m ahead (z), frontal: tag x = camera -x? The vehicle looks along -world x, so the
  // camera's right (x) is world +y = tag x; tag y (world z, up) is camera -y; tag z (world x) is camera -z.
  Eigen::Isometry3d T_cam_tag = Eigen::Isometry3d::Identity();
  T_cam_tag.linear() = Eigen::Vector3d(1, -1, -1).asDiagonal();
  T_cam_tag.translation() = Eigen::Vector3d(0, 0, 2);
  const Eigen::Isometry3d T_world_base = tagloc::vehiclePoseFromTag(T_world_tag, T_cam_tag, T_base_cam);
  EXPECT_LT((T_world_base.translation() - Eigen::Vector3d(2, 0, 0)).norm(), 1e-9);
  EXPECT_LT((T_world_base.linear().col(0) - Eigen::Vector3d(-1, 0, 0)).norm(), 1e-9);  // facing the tag
  EXPECT_LT((T_world_base.linear().col(2) - Eigen::Vector3d(0, 0, 1)).norm(), 1e-9);   // upright
}

TEST(VehiclePose, Eq6PrefersNearAndFrontal)
{
  std::vector<tagloc::TagObservation> obs(3);
  obs[0].distance = 3.0;
  obs[0].viewing_angle = 0.0;
  obs[1].distance = 1.0;
  obs[1].viewing_angle = 0.1;
  obs[2].distance = 1.0;
  obs[2].viewing_angle = 0.8;
  EXPECT_EQ(tagloc::mostReliableTag(obs), 1);
  // score = d / 1 m + angle / 0.5 rad: 3.0, 1.2, 2.6.
  EXPECT_NEAR(tagloc::reliabilityScore(obs[0]), 3.0, 1e-12);
  EXPECT_NEAR(tagloc::reliabilityScore(obs[1]), 1.2, 1e-12);
  EXPECT_NEAR(tagloc::reliabilityScore(obs[2]), 2.6, 1e-12);
  // An oblique near tag loses against a frontal one slightly further away.
  obs[1].viewing_angle = 0.9;
  obs[0].distance = 1.5;
  obs[2].distance = 2.0;
  EXPECT_EQ(tagloc::mostReliableTag(obs), 0);
  // Weights change the trade-off: with angle ignored (huge scale), nearest wins.
  tagloc::TagChoiceWeights w;
  w.angle_scale = 1e9;
  EXPECT_EQ(tagloc::mostReliableTag(obs, w), 1);
  EXPECT_EQ(tagloc::mostReliableTag({}), -1);
}
