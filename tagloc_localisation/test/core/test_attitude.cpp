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

/// An IMU mounted R_cam_imu on a camera at R_world_cam, whose gravity frame G is the world's turned by `psi` about up
/// (world z up here), with `tilt` (rad) of roll, pitch and yaw noise.
ImuAttitude imuSeeing(const Eigen::Matrix3d& R_world_cam, const Eigen::Matrix3d& R_cam_imu, double psi, double tilt,
                      std::mt19937* rng)
{
  std::normal_distribution<double> n(0.0, 1.0);
  psi += tilt * n(*rng);  // the yaw's own short-term noise, as large as the tilt's here
  const Eigen::Matrix3d R_world_G = Eigen::AngleAxisd(psi, Eigen::Vector3d::UnitZ()).toRotationMatrix();
  const Eigen::Matrix3d noise(Eigen::AngleAxisd(tilt * n(*rng), Eigen::Vector3d::UnitX()) *
                              Eigen::AngleAxisd(tilt * n(*rng), Eigen::Vector3d::UnitY()));
  ImuAttitude a;
  a.R_cam_imu = R_cam_imu;
  a.q_G_imu = Eigen::Quaterniond(noise * R_world_G.transpose() * R_world_cam * R_cam_imu);
  return a;
}

/// Angle about the world's z between two rotations' images of a horizontal-ish camera axis.
double headingError(const Eigen::Matrix3d& a, const Eigen::Matrix3d& b)
{
  const Eigen::AngleAxisd d(a * b.transpose());
  return (d.angle() * d.axis()).z();
}

TEST(AttitudeAiding, TiesTheImuYawToTheWorldAndLosesTrustInGaps)
{
  const Eigen::Vector3d down(0, 0, -1);
  const Eigen::Matrix3d R_cam_imu = rotationFromRollPitchYaw(0.1, -0.2, 1.5);
  const double tilt = 0.002;
  AttitudeAidingParams params;
  params.tilt_sigma = tilt;
  params.heading_noise = tilt;
  AttitudeAiding aiding(params);
  std::mt19937 rng(5);
  std::uniform_real_distribution<double> u(-0.4, 0.4);
  std::normal_distribution<double> n(0.0, 1.0);
  const double psi0 = 2.1, drift = 2.9e-4;  // rad, rad/s: 1 deg/min
  const auto camAt = [&](double t)
  { return Eigen::Matrix3d(rotationFromRollPitchYaw(-1.5 + 0.2 * std::sin(t), 0.1 * std::cos(t), 0.3 * t)); };
  // no tie yet: gravity only
  auto p0 = aiding.prior(0.0, imuSeeing(camAt(0), R_cam_imu, psi0, tilt, &rng), down, 0.001);
  ASSERT_TRUE(p0);
  EXPECT_FALSE(p0->has_heading);
  EXPECT_NEAR((p0->down_cam - camAt(0).transpose() * down).norm(), 0.0, 5 * tilt);
  // a loose pose (rotation about down known to 2 deg) does not tie it
  aiding.update(0.0, imuSeeing(camAt(0), R_cam_imu, psi0, tilt, &rng), down, camAt(0),
                std::pow(0.035, 2) * Eigen::Matrix3d::Identity(), false);
  EXPECT_FALSE(aiding.tied());
  // 10 s of poses known to 0.3 deg at 10 Hz, the IMU's yaw drifting: the tie follows it, as sure as it says
  double nees = 0.0;
  int n_nees = 0;
  const double pose_sigma = 0.005;
  // the IMU's yaw: a linear drift and a random walk of the density the aiding assumes
  double walk = 0.0;
  for (int k = 0; k <= 100; ++k)
  {
    walk += params.heading_random_walk * std::sqrt(0.1) * n(rng);
    const double t = 0.1 * k, psi = psi0 + drift * t + walk;
    const Eigen::Matrix3d truth = camAt(t);
    const ImuAttitude imu = imuSeeing(truth, R_cam_imu, psi, tilt, &rng);
    if (k > 10)
    {
      const auto p = aiding.prior(t, imu, down, 0.0);
      ASSERT_TRUE(p && p->has_heading);
      const double e = headingError(p->R_world_cam, truth);
      nees += e * e / (p->heading_sigma * p->heading_sigma);
      ++n_nees;
    }
    const Eigen::Matrix3d est =
        Eigen::AngleAxisd(pose_sigma * n(rng), Eigen::Vector3d::UnitZ()).toRotationMatrix() * truth;
    aiding.update(t, imu, down, est, pose_sigma * pose_sigma * Eigen::Matrix3d::Identity(), false);
  }
  EXPECT_TRUE(aiding.tied());
  EXPECT_GT(nees / n_nees, 0.3);
  EXPECT_LT(nees / n_nees, 2.5);
  // a wrong pose (10 deg off about down) is gated; five in a row drop the tie
  for (int k = 0; k < 4; ++k)
  {
    const double t = 10.1 + 0.1 * k;
    const Eigen::Matrix3d truth = camAt(t);
    aiding.update(t, imuSeeing(truth, R_cam_imu, psi0 + drift * t + walk, tilt, &rng), down,
                  Eigen::AngleAxisd(0.17, Eigen::Vector3d::UnitZ()).toRotationMatrix() * truth,
                  pose_sigma * pose_sigma * Eigen::Matrix3d::Identity(), false);
  }
  EXPECT_TRUE(aiding.tied());
  {
    const double t = 10.6;
    const auto p = aiding.prior(t, imuSeeing(camAt(t), R_cam_imu, psi0 + drift * t + walk, tilt, &rng), down, 0.0);
    ASSERT_TRUE(p && p->has_heading);
    EXPECT_LT(std::abs(headingError(p->R_world_cam, camAt(t))), 4 * p->heading_sigma);
  }
  // a gap: the tie's sigma grows as the random walk, and beyond heading_max_sigma the prior has no heading
  const double s1 = aiding.headingSigma(11.0), s2 = aiding.headingSigma(111.0);
  EXPECT_NEAR(s2 * s2 - s1 * s1, 100.0 * params.heading_random_walk * params.heading_random_walk, 1e-12);
  const auto late = aiding.prior(2000.0, imuSeeing(camAt(0), R_cam_imu, psi0, tilt, &rng), down, 0.0);
  ASSERT_TRUE(late);
  EXPECT_FALSE(late->has_heading);
  aiding.update(10.5, imuSeeing(camAt(10.5), R_cam_imu, psi0, tilt, &rng), down,
                Eigen::AngleAxisd(0.17, Eigen::Vector3d::UnitZ()).toRotationMatrix() * camAt(10.5),
                pose_sigma * pose_sigma * Eigen::Matrix3d::Identity(), false);
  EXPECT_FALSE(aiding.tied()) << "the fifth disagreeing pose in a row drops the tie";
  // non-finite input: no prior
  ImuAttitude bad;
  bad.q_G_imu = Eigen::Quaterniond(NAN, 0, 0, 0);
  EXPECT_FALSE(aiding.prior(0.0, bad, down, 0.0));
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
