// The odometry filter on seeded synthetic trajectories: an IMU made from the exact motion (noise, biases), poses at
// 10 Hz with a known covariance delivered late, depths at 20 Hz; accuracy, dead reckoning through stretches without
// poses against the covariance (NEES), gating, stops and restarts.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <optional>
#include <random>
#include <vector>

#include "tagloc_localisation/odometry_filter.h"
#include "tagloc_localisation/se3.h"

namespace tagloc
{
namespace
{
constexpr double kG = 9.80665;
constexpr double kDeg = M_PI / 180.0;

/// A smooth seeded motion of base in a world frame whose down is not -z (the reference tag's frame is arbitrary).
struct Motion
{
  Eigen::Matrix3d R_world_level;  ///< the world's axes in a z-up frame
  double a[3], w[3], ph[3], yaw_rate, tilt;

  explicit Motion(std::mt19937& rng)
  {
    std::uniform_real_distribution<double> u(0.0, 1.0);
    R_world_level = rotationFromRollPitchYaw(2.0 * u(rng) - 1.0, 2.0 * u(rng) - 1.0, 6.0 * u(rng)).transpose();
    for (int i = 0; i < 3; ++i)
    {
      a[i] = 0.3 + 0.7 * u(rng);    // m
      w[i] = 0.15 + 0.25 * u(rng);  // rad/s: accelerations up to about 0.1 m/s^2
      ph[i] = 6.28 * u(rng);
    }
    a[2] *= 0.4;
    yaw_rate = 0.1 + 0.2 * u(rng);
    tilt = 0.05 + 0.1 * u(rng);
  }
  Eigen::Vector3d down() const
  {
    return R_world_level * -Eigen::Vector3d::UnitZ();
  }
  Eigen::Isometry3d T_world_base(double t) const
  {
    Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
    Eigen::Vector3d p_level(a[0] * std::sin(w[0] * t + ph[0]), a[1] * std::sin(w[1] * t + ph[1]),
                            -1.0 + a[2] * std::sin(w[2] * t + ph[2]));
    const Eigen::Matrix3d R_level = rotationFromRollPitchYaw(tilt * std::sin(0.3 * t), tilt * std::cos(0.23 * t),
                                                             yaw_rate * t + 0.5 * std::sin(0.2 * t));
    T.linear() = R_world_level * R_level;
    T.translation() = R_world_level * p_level;
    return T;
  }
};

struct Sensors
{
  double gyro_noise = 1.7e-4, accel_noise = 2e-3;  // densities
  double gyro_bias = 0.0035, accel_bias = 0.05;    // per axis, constant
  double pose_sigma_p = 0.005, pose_sigma_r = 0.0035;
  double depth_sigma = 0.015, depth_offset = 0.04;
};

class Scenario
{
public:
  Scenario(unsigned seed, const Eigen::Isometry3d& T_base_imu) : rng_(seed), motion_(rng_), T_base_imu_(T_base_imu)
  {
    std::normal_distribution<double> n(0.0, 1.0);
    gyro_bias_ = Eigen::Vector3d(n(rng_), n(rng_), n(rng_)) * sensors_.gyro_bias;
    accel_bias_ = Eigen::Vector3d(n(rng_), n(rng_), n(rng_)) * sensors_.accel_bias;
  }

  const Motion& motion() const
  {
    return motion_;
  }

  InertialReading reading(double t, double rate)
  {
    const double h = 1e-3;
    const Eigen::Isometry3d Tm = motion_.T_world_base(t - h) * T_base_imu_, T0 = motion_.T_world_base(t) * T_base_imu_,
                            Tp = motion_.T_world_base(t + h) * T_base_imu_;
    const Eigen::Vector3d omega = logRotation(Tm.linear().transpose() * Tp.linear()) / (2.0 * h);
    const Eigen::Vector3d acc = (Tp.translation() - 2.0 * T0.translation() + Tm.translation()) / (h * h);
    const Eigen::Vector3d f = T0.linear().transpose() * (acc - kG * motion_.down());
    std::normal_distribution<double> n(0.0, 1.0);
    InertialReading r;
    r.stamp = t;
    r.angular_velocity =
        omega + gyro_bias_ + Eigen::Vector3d(n(rng_), n(rng_), n(rng_)) * sensors_.gyro_noise * std::sqrt(rate);
    r.linear_acceleration =
        f + accel_bias_ + Eigen::Vector3d(n(rng_), n(rng_), n(rng_)) * sensors_.accel_noise * std::sqrt(rate);
    r.down_imu = T0.linear().transpose() * motion_.down();
    return r;
  }

  Eigen::Isometry3d pose(double t, Matrix6d* covariance)
  {
    std::normal_distribution<double> n(0.0, 1.0);
    Eigen::Isometry3d T = motion_.T_world_base(t);
    const Eigen::Vector3d dp = Eigen::Vector3d(n(rng_), n(rng_), n(rng_)) * sensors_.pose_sigma_p;
    const Eigen::Vector3d dr = Eigen::Vector3d(n(rng_), n(rng_), n(rng_)) * sensors_.pose_sigma_r;
    T.translation() += dp;
    T.linear() = expRotation(dr) * T.linear();
    covariance->setZero();
    covariance->diagonal() << Eigen::Vector3d::Constant(std::pow(sensors_.pose_sigma_p, 2)),
        Eigen::Vector3d::Constant(std::pow(sensors_.pose_sigma_r, 2));
    return T;
  }

  /// Depth below the surface of a sensor at pressure_in_base: the world's origin 2 m deep, plus the sensor's offset.
  double depth(double t, const Eigen::Vector3d& pressure_in_base)
  {
    std::normal_distribution<double> n(0.0, sensors_.depth_sigma);
    return 2.0 + sensors_.depth_offset + motion_.down().dot(motion_.T_world_base(t) * pressure_in_base) + n(rng_);
  }

  Sensors sensors_;

private:
  std::mt19937 rng_;
  Motion motion_;
  Eigen::Isometry3d T_base_imu_;
  Eigen::Vector3d gyro_bias_, accel_bias_;
};

Eigen::Isometry3d tankMount()
{
  return fromXyzYawPitchRoll(0.05, -0.03, 0.10, 1.5708, 0.0, 0.0);
}

double positionNees(const OdometryEstimate& e, const Eigen::Isometry3d& truth)
{
  const Eigen::Vector3d d = truth.translation() - e.T_world_base.translation();
  return d.dot(e.pose_covariance.block<3, 3>(0, 0).ldlt().solve(d));
}

struct RunFigures
{
  std::vector<double> errors_with_poses, nees_with_poses;
  double gap_error_at_2s = -1.0, gap_nees_at_2s = -1.0, gap_vertical_at_8s = -1.0;
  std::vector<double> gap_nees;
  double max_step = 0.0;  ///< between consecutive estimates, after 5 s and away from the gap
  int estimates = 0, readings = 0;
};

/// 100 Hz readings, 10 Hz poses delivered 60 ms late (and none in [gap_begin, gap_end)), 20 Hz depths.
RunFigures run(unsigned seed, double duration, double gap_begin, double gap_end, bool with_depth,
               OdometryFilter* filter_out = nullptr)
{
  Scenario sc(seed, tankMount());
  const Eigen::Vector3d pressure_in_base(0.0, 0.0, 0.05);
  OdometryFilter local;
  OdometryFilter& f = filter_out ? *filter_out : local;
  f.setImuMount(tankMount());
  f.setPressureSensor(pressure_in_base);
  f.setGravity(sc.motion().down());
  f.setReferenceDepth(2.0 + sc.sensors_.depth_offset, 0.005);
  RunFigures out;
  const double rate = 100.0;
  std::vector<std::pair<double, double>> pending;  // (stamp of the image, delivery time)
  int next_pose = 0;
  std::optional<Eigen::Vector3d> previous;
  for (int k = 0; k * 0.01 <= duration; ++k)
  {
    const double t = k / rate;
    f.addReading(sc.reading(t, rate));
    ++out.readings;
    // the pose of the image at next_pose * 0.1 arrives 60 ms after it
    while (next_pose * 0.1 + 0.06 <= t + 1e-9)
    {
      const double ti = next_pose * 0.1;
      ++next_pose;
      if (ti >= gap_begin && ti < gap_end)
      {
        continue;
      }
      Matrix6d C;
      const Eigen::Isometry3d T = sc.pose(ti, &C);
      f.addPose(ti, T, C);
    }
    if (with_depth && k % 5 == 0)
    {
      f.addDepth(t, sc.depth(t, pressure_in_base), sc.sensors_.depth_sigma);
    }
    const std::optional<OdometryEstimate> e = f.estimate();
    if (!e)
    {
      previous.reset();
      continue;
    }
    ++out.estimates;
    const Eigen::Isometry3d truth = sc.motion().T_world_base(e->stamp);
    const double err = (truth.translation() - e->T_world_base.translation()).norm();
    const bool settled = t > 5.0 && (t < gap_begin || t > gap_end + 1.0);
    if (previous && settled)
    {
      out.max_step = std::max(out.max_step, (e->T_world_base.translation() - *previous).norm());
    }
    previous = e->T_world_base.translation();
    const bool in_gap = t >= gap_begin + 0.06 && t < gap_end;
    if (!in_gap && t > 5.0)
    {
      out.errors_with_poses.push_back(err);
      out.nees_with_poses.push_back(positionNees(*e, truth));
    }
    if (in_gap)
    {
      out.gap_nees.push_back(positionNees(*e, truth));
      if (std::abs(t - (gap_begin + 2.0)) < 0.005)
      {
        out.gap_error_at_2s = err;
        out.gap_nees_at_2s = positionNees(*e, truth);
      }
      if (std::abs(t - (gap_begin + 8.0)) < 0.005)
      {
        out.gap_vertical_at_8s = std::abs(sc.motion().down().dot(truth.translation() - e->T_world_base.translation()));
      }
    }
  }
  return out;
}

double mean(const std::vector<double>& v)
{
  double s = 0.0;
  for (double x : v)
  {
    s += x;
  }
  return v.empty() ? 0.0 : s / v.size();
}

double rms(const std::vector<double>& v)
{
  double s = 0.0;
  for (double x : v)
  {
    s += x * x;
  }
  return v.empty() ? 0.0 : std::sqrt(s / v.size());
}

}  // namespace

TEST(OdometryFilter, WithPosesItIsBetterThanThePosesAndConsistent)
{
  std::vector<double> errors, nees;
  for (unsigned seed = 1; seed <= 10; ++seed)
  {
    const RunFigures r = run(seed, 40.0, 1e9, 1e9, true);
    // the first pose (image at 0 s) arrives with the seventh reading; from then on an estimate with every reading
    EXPECT_EQ(r.estimates, r.readings - 6) << "seed " << seed;
    errors.insert(errors.end(), r.errors_with_poses.begin(), r.errors_with_poses.end());
    nees.insert(nees.end(), r.nees_with_poses.begin(), r.nees_with_poses.end());
    EXPECT_LT(r.max_step, 0.01) << "seed " << seed;
  }
  // poses of 5 mm per axis (8.7 mm in 3-D) at 10 Hz, smoothed by the IMU between them
  EXPECT_LT(rms(errors), 0.0087);
  EXPECT_GT(mean(nees), 1.5);
  EXPECT_LT(mean(nees), 4.5);
  std::printf("with poses: RMS %.2f mm over %zu estimates, mean position NEES %.2f (3 dof)\n", 1e3 * rms(errors),
              errors.size(), mean(nees));
}

TEST(OdometryFilter, DeadReckonsThroughTenSecondsWithoutPosesWithinItsCovariance)
{
  std::vector<double> at2, nees2, gap_nees, vertical;
  for (unsigned seed = 1; seed <= 20; ++seed)
  {
    const RunFigures r = run(seed, 45.0, 25.0, 35.0, true);
    ASSERT_GE(r.gap_error_at_2s, 0.0) << "seed " << seed << ": no estimate 2 s into the gap";
    at2.push_back(r.gap_error_at_2s);
    nees2.push_back(r.gap_nees_at_2s);
    gap_nees.insert(gap_nees.end(), r.gap_nees.begin(), r.gap_nees.end());
    vertical.push_back(r.gap_vertical_at_8s);
  }
  // poses of 5 mm per axis leave the velocity known to about 6 mm/s per axis when they stop: 2 s later most runs are
  // within 5 cm, and every one within its covariance
  const double worst = *std::max_element(at2.begin(), at2.end());
  const long within = std::count_if(at2.begin(), at2.end(), [](double e) { return e < 0.05; });
  EXPECT_LT(rms(at2), 0.035);
  EXPECT_GE(within, 18);
  int covered = 0;
  for (double n : nees2)
  {
    covered += n < 11.34 ? 1 : 0;  // chi-square 3 dof, 99 %
  }
  EXPECT_GE(covered, 18);
  EXPECT_GT(mean(gap_nees), 0.5);
  EXPECT_LT(mean(gap_nees), 6.0);
  // the depth keeps the vertical while the horizontal drifts
  EXPECT_LT(*std::max_element(vertical.begin(), vertical.end()), 0.03);
  std::printf(
      "2 s into the gap: worst %.1f mm, RMS %.1f mm, %ld of 20 within 5 cm, %d of 20 within the 99 %% ellipsoid; mean "
      "NEES over the "
      "gap %.2f; vertical 8 s in: worst %.1f mm\n",
      1e3 * worst, 1e3 * rms(at2), within, covered, mean(gap_nees),
      1e3 * *std::max_element(vertical.begin(), vertical.end()));
}

TEST(OdometryFilter, LateMeasurementsGiveTheSameEstimateAsTimelyOnes)
{
  Scenario a(7, tankMount());
  OdometryFilter late, timely;
  for (OdometryFilter* f : {&late, &timely})
  {
    f->setImuMount(tankMount());
    f->setGravity(a.motion().down());
  }
  std::vector<std::pair<double, Eigen::Isometry3d>> queued;
  Matrix6d C;
  for (int k = 0; k <= 1000; ++k)
  {
    const double t = k * 0.01;
    const InertialReading r = a.reading(t, 100.0);
    if (k % 10 == 0)
    {
      const Eigen::Isometry3d T = a.pose(t, &C);
      timely.addReading(r);
      timely.addPose(t, T, C);
      late.addReading(r);
      queued.emplace_back(t, T);
    }
    else
    {
      timely.addReading(r);
      late.addReading(r);
    }
    // poses reach `late` 0.15 s after their image
    while (!queued.empty() && queued.front().first + 0.15 <= t + 1e-9)
    {
      late.addPose(queued.front().first, queued.front().second, C);
      queued.erase(queued.begin());
    }
  }
  // the last poses are still on their way: deliver them
  for (const auto& q : queued)
  {
    late.addPose(q.first, q.second, C);
  }
  const std::optional<OdometryEstimate> el = late.estimate(), et = timely.estimate();
  ASSERT_TRUE(el && et);
  EXPECT_NEAR((el->T_world_base.translation() - et->T_world_base.translation()).norm(), 0.0, 1e-9);
  EXPECT_NEAR(rotationDistance(el->T_world_base, et->T_world_base), 0.0, 1e-9);
  EXPECT_NEAR((el->pose_covariance - et->pose_covariance).norm(), 0.0, 1e-12);
  EXPECT_EQ(late.counters().too_late, 0u);
}

// ~pose with the odometry (pose_from_odometry): the estimate at each pose's own stamp, right after it, is the same
// whether the pose came on time or 0.15 s late (after the IMU ran past it), and better than the poses themselves.
TEST(OdometryFilter, TheEstimateAtALatePosesStampIsTheTimelyOne)
{
  Scenario a(11, tankMount());
  OdometryFilter late, timely;
  for (OdometryFilter* f : {&late, &timely})
  {
    f->setImuMount(tankMount());
    f->setGravity(a.motion().down());
  }
  struct Queued
  {
    double t;
    Eigen::Isometry3d T;
  };
  std::vector<Queued> queued;
  std::vector<std::optional<OdometryEstimate>> at_timely, at_late;
  std::vector<double> pose_err, est_err;
  Matrix6d C;
  const auto deliver = [&](const Queued& q)
  {
    std::optional<OdometryEstimate> e;
    late.addPose(q.t, q.T, C, &e);
    at_late.push_back(e);
  };
  for (int k = 0; k <= 2000; ++k)
  {
    const double t = k * 0.01;
    const InertialReading r = a.reading(t, 100.0);
    timely.addReading(r);
    late.addReading(r);
    if (k % 10 == 0)
    {
      const Eigen::Isometry3d T = a.pose(t, &C);
      std::optional<OdometryEstimate> e;
      timely.addPose(t, T, C, &e);
      at_timely.push_back(e);
      queued.push_back({t, T});
      if (e && t > 5.0)
      {
        const Eigen::Vector3d truth = a.motion().T_world_base(t).translation();
        pose_err.push_back((T.translation() - truth).norm());
        est_err.push_back((e->T_world_base.translation() - truth).norm());
      }
    }
    while (!queued.empty() && queued.front().t + 0.15 <= t + 1e-9)
    {
      deliver(queued.front());
      queued.erase(queued.begin());
    }
  }
  for (const Queued& q : queued)
  {
    deliver(q);
  }
  ASSERT_EQ(at_late.size(), at_timely.size());
  for (std::size_t i = 0; i < at_late.size(); ++i)
  {
    ASSERT_EQ(at_late[i].has_value(), at_timely[i].has_value()) << "pose " << i;
    if (!at_late[i])
    {
      continue;
    }
    EXPECT_NEAR(at_late[i]->stamp, 0.1 * i, 1e-9);
    EXPECT_NEAR(at_late[i]->stamp, at_timely[i]->stamp, 1e-12);
    EXPECT_NEAR((at_late[i]->T_world_base.translation() - at_timely[i]->T_world_base.translation()).norm(), 0.0, 1e-9);
    EXPECT_NEAR(rotationDistance(at_late[i]->T_world_base, at_timely[i]->T_world_base), 0.0, 1e-9);
  }
  ASSERT_GT(est_err.size(), 100u);
  // the poses are 5 mm per axis (8.7 mm in 3-D); the IMU's motion between them carries the earlier ones forward
  std::printf("estimate at the poses' stamps: RMS %.2f mm, the poses %.2f mm (%zu poses)\n", 1e3 * rms(est_err),
              1e3 * rms(pose_err), est_err.size());
  EXPECT_LT(rms(est_err), 0.6 * rms(pose_err));
}

TEST(OdometryFilter, AnOutlierPoseIsRefusedAndAMovedVehicleRestartsIt)
{
  Scenario sc(3, tankMount());
  OdometryFilter f;
  f.setImuMount(tankMount());
  f.setGravity(sc.motion().down());
  Matrix6d C;
  auto step = [&](int k, const Eigen::Vector3d& offset)
  {
    const double t = k * 0.01;
    f.addReading(sc.reading(t, 100.0));
    if (k % 10 == 0)
    {
      Eigen::Isometry3d T = sc.pose(t, &C);
      T.translation() += offset;
      return f.addPose(t, T, C);
    }
    return OdometryUpdate::kIgnored;
  };
  for (int k = 0; k < 1000; ++k)
  {
    step(k, Eigen::Vector3d::Zero());
  }
  std::optional<OdometryEstimate> at_outlier;
  {
    f.addReading(sc.reading(10.0, 100.0));
    Eigen::Isometry3d T = sc.pose(10.0, &C);
    T.translation() += Eigen::Vector3d(0.3, 0.0, 0.0);
    EXPECT_EQ(f.addPose(10.0, T, C, &at_outlier), OdometryUpdate::kRejected);
  }
  // refused: the estimate at its stamp is the IMU's prediction, not pulled towards it
  ASSERT_TRUE(at_outlier);
  EXPECT_NEAR(at_outlier->stamp, 10.0, 1e-12);
  EXPECT_LT((at_outlier->T_world_base.translation() - sc.motion().T_world_base(10.0).translation()).norm(), 0.02);
  const std::optional<OdometryEstimate> e = f.estimate();
  ASSERT_TRUE(e);
  EXPECT_LT((e->T_world_base.translation() - sc.motion().T_world_base(10.0).translation()).norm(), 0.02);
  // the vehicle's poses move by 0.3 m for good (e.g. a new map's origin): after max_rejections it follows them
  OdometryUpdate last = OdometryUpdate::kIgnored;
  int k = 1001;
  for (int n = 1; n < OdometryFilterParams().max_rejections; ++k)
  {
    const OdometryUpdate u = step(k, Eigen::Vector3d(0.3, 0.0, 0.0));
    if (u != OdometryUpdate::kIgnored)
    {
      last = u;
      ++n;
    }
  }
  EXPECT_EQ(last, OdometryUpdate::kStarted);
  for (int end = k + 200; k < end; ++k)
  {
    step(k, Eigen::Vector3d(0.3, 0.0, 0.0));
  }
  const std::optional<OdometryEstimate> moved = f.estimate();
  ASSERT_TRUE(moved);
  EXPECT_LT((moved->T_world_base.translation() - sc.motion().T_world_base(moved->stamp).translation() -
             Eigen::Vector3d(0.3, 0.0, 0.0))
                .norm(),
            0.03);
}

// Poses from several tags have no mirrored twin: when the gate refuses a second one in a row, the filter restarts its
// position and orientation at it (restart_tags), keeping its own velocity; one alone, or one-tag poses, are refused.
TEST(OdometryFilter, TwoRefusedPosesOfSeveralTagsWithNoneAcceptedBetweenRestartIt)
{
  for (const int restart_tags : {2, 0})
  {
    Scenario sc(13, tankMount());
    OdometryFilterParams params;
    params.restart_tags = restart_tags;
    OdometryFilter f(params);
    f.setImuMount(tankMount());
    f.setGravity(sc.motion().down());
    Matrix6d C;
    const Eigen::Vector3d offset(0.0, 0.05, 0.0);
    std::optional<OdometryEstimate> at;
    OdometryUpdate one = OdometryUpdate::kIgnored, first = OdometryUpdate::kIgnored, several = OdometryUpdate::kIgnored;
    Eigen::Isometry3d moved = Eigen::Isometry3d::Identity();
    for (int k = 0; k <= 1020; ++k)
    {
      const double t = k * 0.01;
      f.addReading(sc.reading(t, 100.0));
      if (k % 10 != 0)
      {
        continue;
      }
      Eigen::Isometry3d T = sc.pose(t, &C);
      if (k < 1000)
      {
        f.addPose(t, T, C);
        continue;
      }
      T.translation() += offset;
      if (k == 1000)
      {
        one = f.addPose(t, T, C, nullptr, 1);
      }
      else if (k == 1010)
      {
        first = f.addPose(t, T, C, nullptr, 3);
      }
      else
      {
        moved = T;
        several = f.addPose(t, T, C, &at, 3);
      }
    }
    EXPECT_EQ(one, OdometryUpdate::kRejected);
    EXPECT_EQ(first, OdometryUpdate::kRejected);
    ASSERT_TRUE(at);
    if (restart_tags == 0)
    {
      EXPECT_EQ(several, OdometryUpdate::kRejected);
      EXPECT_GT((at->T_world_base.translation() - moved.translation()).norm(), 0.03);
      continue;
    }
    EXPECT_EQ(several, OdometryUpdate::kStarted);
    // the pose sets the position (the forgotten one weighs 1 m^2 against its 25 mm^2)
    EXPECT_NEAR((at->T_world_base.translation() - moved.translation()).norm(), 0.0, 1e-5);
    // the filter's own velocity, not zero (the vehicle moves at up to about 0.3 m/s)
    const double h = 1e-3;
    const Eigen::Isometry3d Ta = sc.motion().T_world_base(10.2 - h), Tb = sc.motion().T_world_base(10.2 + h);
    const Eigen::Vector3d v_base = Tb.linear().transpose() * (Tb.translation() - Ta.translation()) / (2.0 * h);
    EXPECT_GT(v_base.norm(), 0.05);
    EXPECT_LT((at->linear_velocity - v_base).norm(), 0.02) << "velocity " << at->linear_velocity.transpose();
  }
}

// ~pose from the odometry: its estimate where it took the image's pose; its prediction where it refused the pose only
// when the prediction knows the position better than the image; else the image's own.
TEST(OdometryFilter, PoseFromOdometryTakesThePredictionOnlyWhenItIsTheSurerOne)
{
  OdometryEstimate e;
  e.pose_covariance = Matrix6d::Identity() * 1e-6;  // 1 mm
  const Matrix6d image_far = Matrix6d::Identity() * 1e-4, image_near = Matrix6d::Identity() * 1e-8;
  for (const OdometryUpdate u : {OdometryUpdate::kAccepted, OdometryUpdate::kStarted})
  {
    EXPECT_TRUE(poseFromOdometry(u, e, image_near));
  }
  EXPECT_TRUE(poseFromOdometry(OdometryUpdate::kRejected, e, image_far));
  EXPECT_FALSE(poseFromOdometry(OdometryUpdate::kRejected, e, image_near));
  EXPECT_FALSE(poseFromOdometry(OdometryUpdate::kAccepted, std::nullopt, image_far));
  for (const OdometryUpdate u : {OdometryUpdate::kIgnored, OdometryUpdate::kTooLate})
  {
    EXPECT_FALSE(poseFromOdometry(u, e, image_far));
  }
}

// An image without a pose of its own: the prediction at its stamp is the state a twin filter had right after the
// reading of that stamp, given every event up to it in stamp order (the filter's later events do not reach back);
// nothing older than the settled state, nothing before the filter runs.
TEST(OdometryFilter, TheEstimateAtAPastStampIsTheStateThenWithoutLaterEvents)
{
  Scenario sc(11, tankMount());
  std::vector<InertialReading> readings;
  for (int k = 0; k <= 400; ++k)
  {
    readings.push_back(sc.reading(k * 0.01, 100.0));
  }
  std::vector<std::pair<double, std::pair<Eigen::Isometry3d, Matrix6d>>> poses;
  for (int i = 0; i * 0.1 <= 3.9; ++i)
  {
    Matrix6d C;
    const Eigen::Isometry3d T = sc.pose(i * 0.1, &C);
    poses.push_back({i * 0.1, {T, C}});
  }
  OdometryFilter f;
  f.setImuMount(tankMount());
  f.setGravity(sc.motion().down());
  EXPECT_FALSE(f.estimateAt(0.0)) << "nothing before the first pose";
  std::size_t next_pose = 0;
  for (const InertialReading& r : readings)
  {
    f.addReading(r);
    // each pose 60 ms late: when the query below comes, two poses after its stamp are in
    while (next_pose < poses.size() && poses[next_pose].first + 0.06 <= r.stamp + 1e-9)
    {
      f.addPose(poses[next_pose].first, poses[next_pose].second.first, poses[next_pose].second.second);
      ++next_pose;
    }
  }
  // a reading's stamp, a pose's (the reading's before it), a reading's after a pose
  for (const double query : {readings[373].stamp, poses[38].first, readings[387].stamp})
  {
    OdometryFilter twin;
    twin.setImuMount(tankMount());
    twin.setGravity(sc.motion().down());
    std::size_t p = 0;
    for (const InertialReading& r : readings)
    {
      if (r.stamp > query + 1e-9)
      {
        break;
      }
      while (p < poses.size() && poses[p].first <= r.stamp + 1e-9)
      {
        // a reading before a pose of its stamp, as the filter orders them
        if (std::abs(poses[p].first - r.stamp) < 1e-9)
        {
          break;
        }
        twin.addPose(poses[p].first, poses[p].second.first, poses[p].second.second);
        ++p;
      }
      twin.addReading(r);
      if (p < poses.size() && std::abs(poses[p].first - r.stamp) < 1e-9)
      {
        twin.addPose(poses[p].first, poses[p].second.first, poses[p].second.second);
        ++p;
      }
    }
    const std::optional<OdometryEstimate> at = f.estimateAt(query), then = twin.estimate();
    ASSERT_TRUE(at && then) << query;
    EXPECT_NEAR(at->stamp, query, 1e-9);
    EXPECT_LT((at->T_world_base.translation() - then->T_world_base.translation()).norm(), 1e-9) << query;
    EXPECT_LT(rotationDistance(at->T_world_base, then->T_world_base), 1e-9) << query;
    EXPECT_LT((at->pose_covariance - then->pose_covariance).norm(), 1e-12) << query;
    // the filter's newest estimate is not the one at the query
    EXPECT_GT((f.estimate()->T_world_base.translation() - at->T_world_base.translation()).norm(), 1e-4) << query;
  }
  // between two readings: carried from the one before
  const std::optional<OdometryEstimate> between = f.estimateAt(3.855);
  ASSERT_TRUE(between);
  EXPECT_NEAR(between->stamp, 3.855, 1e-9);
  EXPECT_FALSE(f.estimateAt(3.0)) << "older than the settled state (max_delay 0.5 s behind)";
  EXPECT_FALSE(f.estimateAt(std::nan("")));
}

// The prediction as ~pose for an image without a pose of its own: only with a map tag in view and a position known
// to max_sigma along every direction.
TEST(OdometryFilter, PoseWithoutImagePoseNeedsATagInViewAndASurePrediction)
{
  OdometryEstimate e;
  e.pose_covariance = Matrix6d::Identity() * 1e-6;  // 1 mm
  EXPECT_TRUE(poseWithoutImagePose(e, 1, 0.01));
  EXPECT_FALSE(poseWithoutImagePose(e, 0, 0.01));
  EXPECT_FALSE(poseWithoutImagePose(std::nullopt, 2, 0.01));
  EXPECT_FALSE(poseWithoutImagePose(e, 1, 0.0)) << "0 = never";
  // 12 mm along one diagonal direction only: the largest sigma, not the axes', decides
  const Eigen::Vector3d d = Eigen::Vector3d(1.0, 1.0, 0.0).normalized();
  e.pose_covariance.topLeftCorner<3, 3>() += (0.012 * 0.012 - 1e-6) * d * d.transpose();
  EXPECT_LT(std::sqrt(e.pose_covariance(0, 0)), 0.01);
  EXPECT_FALSE(poseWithoutImagePose(e, 1, 0.01));
  EXPECT_TRUE(poseWithoutImagePose(e, 1, 0.013));
}

// A fast wobble whose rate turns its axis (coning: 5.6 rad/s about an axis that turns at 3 Hz), the vehicle otherwise
// at rest: exact rates at 100 Hz, no pose after the first. Each step's mean rate drifts the orientation by 0.56 deg in
// the second, with the coning term by 0.28; with the parabola through the last three readings as well by 0.01 (a
// fine integration of the same motion); the covariance (gyro noise and each step's integration error) covers it.
TEST(OdometryFilter, FollowsAFastConingMotionOnTheGyroAlone)
{
  const double f = 2.0 * M_PI * 3.0, a = 0.3;
  const auto R_world_imu = [&](double t)
  { return expRotation(Eigen::Vector3d(a * std::sin(f * t), a * std::cos(f * t), 0.0)); };
  const Eigen::Vector3d down(0.0, 0.0, -1.0);
  OdometryFilterParams params;
  params.initial_velocity_sigma = 0.01;  // at rest, and the biases known: the covariance is the integration's
  params.gyro_bias_sigma = 1e-5;
  params.accel_bias_sigma = 1e-3;
  OdometryFilter filter(params);
  filter.setGravity(down);
  const double h = 1e-5;
  const auto reading = [&](double t)
  {
    InertialReading r;
    r.stamp = t;
    r.angular_velocity = logRotation(R_world_imu(t - h).transpose() * R_world_imu(t + h)) / (2.0 * h);
    r.linear_acceleration = R_world_imu(t).transpose() * (-kG * down);  // at rest: the specific force
    return r;
  };
  Matrix6d C = Matrix6d::Zero();
  C.diagonal() << 1e-6, 1e-6, 1e-6, 1e-8, 1e-8, 1e-8;
  filter.addReading(reading(0.0));
  Eigen::Isometry3d T0 = Eigen::Isometry3d::Identity();
  T0.linear() = R_world_imu(0.0);
  ASSERT_EQ(filter.addPose(0.0, T0, C), OdometryUpdate::kStarted);
  double worst = 0.0, worst_nees = 0.0;
  for (int k = 1; k <= 100; ++k)
  {
    const double t = 0.01 * k;
    filter.addReading(reading(t));
    const std::optional<OdometryEstimate> e = filter.estimate();
    ASSERT_TRUE(e) << t;
    const Eigen::Vector3d d = logRotation(R_world_imu(t) * e->T_world_base.linear().transpose());  // world axes
    worst = std::max(worst, d.norm());
    worst_nees = std::max(worst_nees, d.dot(e->pose_covariance.bottomRightCorner<3, 3>().ldlt().solve(d)));
  }
  EXPECT_LT(worst / kDeg, 0.05);
  EXPECT_LT(worst_nees, 11.34);  // chi-square 3 dof, 99 %
  std::printf("coning at 3 Hz, 5.6 rad/s: worst orientation error over 1 s %.4f deg, worst rotation NEES %.2f\n",
              worst / kDeg, worst_nees);
}

TEST(OdometryFilter, FindsTheDepthOffsetAndKeepsItThroughAStop)
{
  // the map's reference depth (2.0 m, 2 mm) leaves out the sensor's own 4 cm offset (Sensors::depth_offset), as a
  // map of the scene's truth does, or the weather since the registration: the poses find it
  Scenario sc(11, tankMount());
  const Eigen::Vector3d pressure_in_base(0.0, 0.0, 0.05);
  OdometryFilter f;
  f.setImuMount(tankMount());
  f.setPressureSensor(pressure_in_base);
  f.setGravity(sc.motion().down());
  f.setReferenceDepth(2.0, 0.002);
  const double truth = 2.0 + sc.sensors_.depth_offset;
  Matrix6d C;
  const auto step = [&](int k, bool with_pose)
  {
    const double t = k * 0.01;
    f.addReading(sc.reading(t, 100.0));
    if (with_pose && k % 10 == 0)
    {
      f.addPose(t, sc.pose(t, &C), C);
    }
    if (k % 5 == 0)
    {
      f.addDepth(t, sc.depth(t, pressure_in_base), sc.sensors_.depth_sigma);
    }
  };
  for (int k = 0; k <= 2000; ++k)
  {
    step(k, true);
  }
  const std::optional<OdometryEstimate> before = f.estimate();
  ASSERT_TRUE(before);
  EXPECT_NEAR(before->depth_offset, truth, 3.0 * before->depth_offset_sigma);
  EXPECT_LT(before->depth_offset_sigma, 0.005);
  EXPECT_NEAR(before->depth_offset, truth, 0.006);
  // the IMU falls silent for 0.5 s (the filter stops), then a pose starts it again
  for (int k = 2051; k <= 2059; ++k)
  {
    f.addReading(sc.reading(k * 0.01, 100.0));
  }
  EXPECT_FALSE(f.estimate());
  ASSERT_EQ(f.addPose(20.6, sc.pose(20.6, &C), C), OdometryUpdate::kStarted);
  const std::optional<OdometryEstimate> after = f.estimate();
  ASSERT_TRUE(after);
  EXPECT_NEAR(after->depth_offset, before->depth_offset, 1e-12) << "a start keeps the offset it found";
  EXPECT_GE(after->depth_offset_sigma, before->depth_offset_sigma);
  EXPECT_LT(after->depth_offset_sigma, before->depth_offset_sigma + 0.002);
  // then 1 s of poses (the velocity: the start does not know it) and 1 s without: the depths keep the vertical at
  // the sensor's true offset, not 4 cm off at the map's
  std::vector<double> vertical;
  for (int k = 2061; k <= 2260; ++k)
  {
    step(k, k <= 2160);
    const std::optional<OdometryEstimate> e = f.estimate();
    ASSERT_TRUE(e);
    if (k > 2160)
    {
      vertical.push_back(
          sc.motion().down().dot(sc.motion().T_world_base(e->stamp).translation() - e->T_world_base.translation()));
    }
  }
  EXPECT_LT(std::abs(mean(vertical)), 0.01);
  EXPECT_LT(rms(vertical), 0.015);
  std::printf(
      "depth offset %.4f m (sigma %.4f, truth %.4f; the map's 2.0); after a stop %.4f (sigma %.4f); vertical "
      "in 1 s without poses 1 s after the start: mean %.1f mm, RMS %.1f mm\n",
      before->depth_offset, before->depth_offset_sigma, truth, after->depth_offset, after->depth_offset_sigma,
      1e3 * mean(vertical), 1e3 * rms(vertical));
}

// A reading at the IMU's full scale stops the filter; the next pose starts it again with the biases it had estimated
// (the sensor's: 0.2 deg/s and 0.05 m/s^2 per axis here). After 2 s of poses it dead-reckons 2 s within 5 cm RMS over
// 10 seeds (37.8 mm; biases started from zero again: 112 mm, worst 167 mm).
TEST(OdometryFilter, AStartAfterAStopKeepsTheEstimatedBiases)
{
  std::vector<double> errors;
  for (unsigned seed = 1; seed <= 10; ++seed)
  {
    Scenario sc(seed, tankMount());
    OdometryFilter f;
    f.setImuMount(tankMount());
    f.setGravity(sc.motion().down());
    Matrix6d C;
    double error = -1.0;
    for (int k = 0; k <= 2400; ++k)
    {
      const double t = k * 0.01;
      InertialReading r = sc.reading(t, 100.0);
      if (k == 2000)
      {
        r.angular_velocity = Eigen::Vector3d(40.0, 0.0, 0.0);  // saturated: the filter stops
      }
      f.addReading(r);
      if (k == 2000)
      {
        EXPECT_FALSE(f.estimate()) << "seed " << seed;
      }
      // poses at 10 Hz, none in the last 2 s (from 22 s)
      if (k % 10 == 0 && t < 22.0 - 1e-9)
      {
        f.addPose(t, sc.pose(t, &C), C);
      }
      if (k == 2400)
      {
        ASSERT_TRUE(f.estimate()) << "seed " << seed;
        error = (f.estimate()->T_world_base.translation() - sc.motion().T_world_base(t).translation()).norm();
      }
    }
    errors.push_back(error);
  }
  EXPECT_LT(rms(errors), 0.05);
  std::printf("2 s without poses, 2 s after a restart: RMS %.1f mm, worst %.1f mm\n", 1e3 * rms(errors),
              1e3 * *std::max_element(errors.begin(), errors.end()));
}

TEST(OdometryFilter, StopsWhenTheImuStopsOrNoPoseComesForTooLong)
{
  Scenario sc(5, Eigen::Isometry3d::Identity());
  OdometryFilter f;
  f.setGravity(sc.motion().down());
  Matrix6d C;
  EXPECT_FALSE(f.estimate()) << "nothing before the first pose";
  for (int k = 0; k <= 500; ++k)
  {
    f.addReading(sc.reading(k * 0.01, 100.0));
    if (k % 10 == 0)
    {
      f.addPose(k * 0.01, sc.pose(k * 0.01, &C), C);
    }
  }
  ASSERT_TRUE(f.estimate());
  // the IMU falls silent; images go on: the poses are not propagated over the silence
  EXPECT_EQ(f.addPose(5.5, sc.pose(5.5, &C), C), OdometryUpdate::kIgnored);
  EXPECT_FALSE(f.estimate());
  // the IMU comes back: the next pose starts it again
  for (int k = 600; k <= 700; ++k)
  {
    f.addReading(sc.reading(k * 0.01, 100.0));
  }
  EXPECT_FALSE(f.estimate());
  EXPECT_EQ(f.addPose(7.0, sc.pose(7.0, &C), C), OdometryUpdate::kStarted);
  ASSERT_TRUE(f.estimate());
  // no pose for longer than max_dead_reckoning: it stops, never publishing an estimate older than that
  const double limit = OdometryFilterParams().max_dead_reckoning;
  double last_seen = 0.0;
  for (int k = 701; k * 0.01 < 7.0 + limit + 2.0; ++k)
  {
    f.addReading(sc.reading(k * 0.01, 100.0));
    if (const std::optional<OdometryEstimate> e = f.estimate())
    {
      last_seen = e->stamp;
      EXPECT_LE(e->since_pose, limit + 1e-9);
    }
  }
  EXPECT_FALSE(f.estimate());
  EXPECT_GT(last_seen, 7.5);
  EXPECT_GE(f.counters().stops_imu_gap, 1u);
  EXPECT_EQ(f.counters().stops_dead_reckoning + f.counters().stops_uncertain, 1u);
}

}  // namespace tagloc
