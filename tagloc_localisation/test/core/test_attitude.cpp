#include <gtest/gtest.h>

#include <cmath>
#include <random>

#include "tagloc_localisation/attitude.h"
#include "tagloc_localisation/se3.h"

namespace tagloc
{
namespace
{
Eigen::Quaterniond rpy(double roll, double pitch, double yaw)
{
  return Eigen::Quaterniond(rotationFromRollPitchYaw(roll, pitch, yaw));
}

TEST(Attitude, DownInImuIsGravityInTheImuFrameWhateverTheYaw)
{
  std::mt19937 rng(11);
  std::uniform_real_distribution<double> a(-0.6, 0.6), yaw(-M_PI, M_PI);
  for (int k = 0; k < 200; ++k)
  {
    const double roll = a(rng), pitch = a(rng);
    const Eigen::Vector3d d1 = downInImu(rpy(roll, pitch, yaw(rng)));
    const Eigen::Vector3d d2 = downInImu(rpy(roll, pitch, yaw(rng)));
    EXPECT_NEAR((d1 - d2).norm(), 0.0, 1e-12);
    // the imu frame's z axis is tilted by the roll and pitch: its angle to "up" is the tilt
    const double tilt = std::acos(std::cos(roll) * std::cos(pitch));
    EXPECT_NEAR(std::acos(-d1.z()), tilt, 1e-9);
  }
  EXPECT_NEAR((downInImu(Eigen::Quaterniond::Identity()) - Eigen::Vector3d(0, 0, -1)).norm(), 0.0, 1e-15);
  // rolled by +90 deg about x: the body y axis points up, gravity is along -y
  EXPECT_NEAR((downInImu(rpy(M_PI / 2, 0, 0)) - Eigen::Vector3d(0, -1, 0)).norm(), 0.0, 1e-12);
}

TEST(Attitude, InterpolatesBetweenSamplesAndNowhereElse)
{
  AttitudeBuffer buffer(2.0, 0.1);
  for (int k = 0; k <= 100; ++k)
  {
    // 100 Hz, roll growing at 0.5 rad/s
    ASSERT_TRUE(buffer.add({10.0 + 0.01 * k, rpy(0.005 * k, 0.1, 0.3)}));
  }
  const auto q = buffer.attitudeAt(10.255);
  ASSERT_TRUE(q);
  EXPECT_NEAR(rollPitchYawOf(q->toRotationMatrix()).x(), 0.1275, 1e-9);
  EXPECT_TRUE(buffer.attitudeAt(11.04));   // within half a gap of the newest
  EXPECT_FALSE(buffer.attitudeAt(11.06));  // beyond it
  EXPECT_TRUE(buffer.attitudeAt(9.96));
  EXPECT_FALSE(buffer.attitudeAt(9.9));
  // out of order, repeated, non-unit and non-finite samples are refused and change nothing
  EXPECT_FALSE(buffer.add({10.5, Eigen::Quaterniond::Identity()}));
  EXPECT_FALSE(buffer.add({11.0, Eigen::Quaterniond::Identity()}));
  EXPECT_FALSE(buffer.add({11.5, Eigen::Quaterniond(2, 0, 0, 0)}));
  EXPECT_FALSE(buffer.add({11.5, Eigen::Quaterniond(NAN, 0, 0, 0)}));
  EXPECT_EQ(buffer.size(), 101u);
  // a gap wider than max_gap is not bridged
  ASSERT_TRUE(buffer.add({11.5, rpy(0, 0, 0)}));
  EXPECT_FALSE(buffer.attitudeAt(11.25));
  // history: samples older than 2 s behind the newest are dropped
  ASSERT_TRUE(buffer.add({12.5, rpy(0, 0, 0)}));
  EXPECT_FALSE(buffer.attitudeAt(10.2));
  EXPECT_EQ(*buffer.newestStamp(), 12.5);
  buffer.clear();
  EXPECT_FALSE(buffer.downAt(12.5));
}

TEST(ScalarBuffer, InterpolatesWithinGapsAndRefusesBadReadings)
{
  ScalarBuffer buffer(2.0, 0.2);
  EXPECT_FALSE(buffer.valueAt(1.0));
  for (int k = 0; k <= 20; ++k)
  {
    // 10 Hz, rising 0.5 per second
    ASSERT_TRUE(buffer.add(10.0 + 0.1 * k, 100.0 + 0.05 * k));
  }
  EXPECT_NEAR(*buffer.valueAt(10.25), 100.125, 1e-12);
  EXPECT_NEAR(*buffer.valueAt(12.09), 101.0, 1e-12);  // within half a gap of the newest
  EXPECT_FALSE(buffer.valueAt(12.11));
  EXPECT_FALSE(buffer.add(11.0, 5.0));  // out of order
  EXPECT_FALSE(buffer.add(12.0, 5.0));  // repeated
  EXPECT_FALSE(buffer.add(12.5, NAN));  // not finite
  EXPECT_FALSE(buffer.add(INFINITY, 1.0));
  EXPECT_EQ(buffer.size(), 21u);
  ASSERT_TRUE(buffer.add(12.5, 0.0));
  EXPECT_FALSE(buffer.valueAt(12.3));  // a gap wider than max_gap is not bridged
  ASSERT_TRUE(buffer.add(14.5, 0.0));
  EXPECT_FALSE(buffer.valueAt(12.0));  // older than the history
  EXPECT_EQ(*buffer.newestStamp(), 14.5);
}

TEST(DepthFromPressure, OneBarOfSeaWaterIsAboutTenMetres)
{
  EXPECT_DOUBLE_EQ(depthFromPressure(101325.0, 101325.0, 1025.0), 0.0);
  EXPECT_NEAR(depthFromPressure(101325.0 + 1025.0 * 9.80665 * 7.5, 101325.0, 1025.0), 7.5, 1e-12);
  EXPECT_NEAR(depthFromPressure(201325.0, 101325.0, 1025.0), 9.94845, 1e-5);
  EXPECT_LT(depthFromPressure(100000.0, 101325.0, 1000.0), 0.0);  // above the surface
}

}  // namespace
}  // namespace tagloc
