// The motion filter on seeded synthetic trajectories: per-image poses with a covariance that has one weak direction
// (a single far tag's swing), independent noise drawn from it; the filter against the raw poses, its covariance
// against its errors (NEES), and the image deciding where it contradicts the prediction.
#include <gtest/gtest.h>

#include <cmath>
#include <random>
#include <vector>

#include "tagloc_localisation/fused_pose.h"
#include "tagloc_localisation/motion_filter.h"
#include "tagloc_localisation/se3.h"

namespace tagloc
{
namespace
{
/// A smooth seeded motion: a slow swim with accelerations of about 0.1 m/s^2 and 0.05 rad/s^2.
struct Swim
{
  double a[6], w[6], ph[6];
  explicit Swim(std::mt19937& rng)
  {
    std::uniform_real_distribution<double> u(0.0, 1.0);
    for (int i = 0; i < 6; ++i)
    {
      a[i] = i < 3 ? 0.3 + 0.7 * u(rng) : 0.1 + 0.2 * u(rng);
      w[i] = 0.15 + 0.25 * u(rng);
      ph[i] = 6.28 * u(rng);
    }
  }
  Eigen::Isometry3d pose(double t) const
  {
    Vector6d v;
    for (int i = 0; i < 6; ++i)
    {
      v[i] = a[i] * std::sin(w[i] * t + ph[i]);
    }
    Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
    T.translation() = v.head<3>();
    T.linear() = rotationFromRollPitchYaw(v[3], v[4], v[5]);
    return T;
  }
};

/// A single far tag's covariance: the camera swinging about the tag 2.8 m ahead along world x (position along y
/// with rotation about z) is known to 60 mm, everything else to 2 mm / 1 mrad.
Matrix6d swingCovariance()
{
  Vector6d weak = Vector6d::Zero();
  weak[1] = 0.06;
  weak[5] = -0.06 / 2.8;
  Vector6d sig;
  sig << 0.002, 0.002, 0.002, 0.001, 0.001, 0.001;
  return Matrix6d(sig.array().square().matrix().asDiagonal()) + weak * weak.transpose();
}

/// A draw from N(0, C) applied to a pose in the covariance's convention.
Eigen::Isometry3d perturbed(const Eigen::Isometry3d& T, const Matrix6d& C, std::mt19937& rng)
{
  std::normal_distribution<double> n(0.0, 1.0);
  Vector6d z;
  for (int i = 0; i < 6; ++i)
  {
    z[i] = n(rng);
  }
  const Vector6d e = Eigen::LLT<Matrix6d>(C).matrixL() * z;
  Eigen::Isometry3d out = T;
  out.translation() += e.head<3>();
  out.linear() = expRotation(e.tail<3>()) * T.linear();
  return out;
}

TEST(MotionFilter, FillsInTheWeakDirectionFromThePastWithAConsistentCovariance)
{
  const Matrix6d C = swingCovariance();
  double raw2 = 0.0, filt2 = 0.0, nees_sum = 0.0;
  int n = 0, restarts = 0;
  for (unsigned seed = 1; seed <= 20; ++seed)
  {
    std::mt19937 rng(seed);
    const Swim swim(rng);
    MotionFilter filter;
    for (int k = 0; k < 100; ++k)  // 10 s at 10 Hz
    {
      const double t = 0.1 * k;
      const Eigen::Isometry3d truth = swim.pose(t);
      const Eigen::Isometry3d z = perturbed(truth, C, rng);
      restarts += filter.update(t, z, C) == MotionUpdate::kRestarted;
      if (k < 20)  // the first 2 s: the velocity is being learnt
      {
        continue;
      }
      raw2 += (z.translation() - truth.translation()).squaredNorm();
      filt2 += (filter.pose().translation() - truth.translation()).squaredNorm();
      nees_sum += nees(poseError(truth, filter.pose()), filter.covariance());
      ++n;
    }
  }
  const double raw = std::sqrt(raw2 / n), filt = std::sqrt(filt2 / n), mean_nees = nees_sum / n;
  std::printf("raw RMS %.1f mm, filtered %.1f mm, NEES %.2f (6 dof), restarts %d\n", 1e3 * raw, 1e3 * filt, mean_nees,
              restarts);
  EXPECT_LT(filt, 0.75 * raw);  // about 0.65 with these accelerations and the default process noise
  EXPECT_GT(mean_nees, 3.0);
  EXPECT_LT(mean_nees, 9.0);
  EXPECT_LE(restarts, 20);  // the 99.9 % gate: about one image in a thousand
}

TEST(MotionFilter, KeepsWhatTheImageMeasuresWell)
{
  // A tight pose (every direction to 1 mm / 0.5 mrad): the filter stays within the image's own uncertainty.
  Vector6d sig;
  sig << 0.001, 0.001, 0.001, 0.0005, 0.0005, 0.0005;
  const Matrix6d C = sig.array().square().matrix().asDiagonal();
  std::mt19937 rng(7);
  const Swim swim(rng);
  MotionFilter filter;
  for (int k = 0; k < 100; ++k)
  {
    const double t = 0.1 * k;
    const Eigen::Isometry3d z = perturbed(swim.pose(t), C, rng);
    filter.update(t, z, C);
    EXPECT_LT(nees(poseError(z, filter.pose()), C), 30.0) << k;
  }
}

TEST(MotionFilter, AnImageThatContradictsThePredictionRestartsIt)
{
  const Matrix6d C = swingCovariance();
  std::mt19937 rng(3);
  const Swim swim(rng);
  MotionFilter filter;
  EXPECT_EQ(filter.update(0.0, swim.pose(0.0), C), MotionUpdate::kStarted);
  for (int k = 1; k < 30; ++k)
  {
    filter.update(0.1 * k, perturbed(swim.pose(0.1 * k), C, rng), C);
  }
  // 0.3 m off along a well-measured axis: the image wins, at once and exactly
  Eigen::Isometry3d jump = swim.pose(3.0);
  jump.translation().z() += 0.3;
  EXPECT_EQ(filter.update(3.0, jump, C), MotionUpdate::kRestarted);
  EXPECT_GT(filter.lastChi2(), filter.params().gate_chi2);
  EXPECT_LT((filter.pose().translation() - jump.translation()).norm(), 1e-12);
  EXPECT_TRUE(filter.covariance().isApprox(C));
  EXPECT_LT(filter.twist().norm(), 1e-12);
  // time going back, a repeated stamp and a gap above max_gap restart it too
  EXPECT_EQ(filter.update(2.0, swim.pose(2.0), C), MotionUpdate::kRestarted);
  EXPECT_EQ(filter.update(2.0, swim.pose(2.0), C), MotionUpdate::kRestarted);
  EXPECT_EQ(filter.update(2.0 + filter.params().max_gap + 0.01, swim.pose(3.1), C), MotionUpdate::kRestarted);
  EXPECT_EQ(filter.update(3.2, swim.pose(3.2), C), MotionUpdate::kUpdated);
  filter.reset();
  EXPECT_FALSE(filter.started());
  EXPECT_EQ(filter.update(3.3, swim.pose(3.3), C), MotionUpdate::kStarted);
}

}  // namespace
}  // namespace tagloc
