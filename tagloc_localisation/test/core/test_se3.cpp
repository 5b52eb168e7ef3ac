#include <gtest/gtest.h>

#include <cmath>
#include <random>

#include "tagloc_localisation/numeric.h"
#include "tagloc_localisation/se3.h"

using tagloc::Vector6d;

namespace
{
Eigen::Isometry3d randomPose(std::mt19937& rng, double max_t = 5.0)
{
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  Eigen::Quaterniond q(u(rng), u(rng), u(rng), u(rng));
  q.normalize();
  return tagloc::fromTranslationQuaternion(Eigen::Vector3d(u(rng), u(rng), u(rng)) * max_t, q);
}

void expectPoseNear(const Eigen::Isometry3d& a, const Eigen::Isometry3d& b, double tol)
{
  EXPECT_LT((a.translation() - b.translation()).norm(), tol);
  EXPECT_LT(tagloc::rotationDistance(a, b), tol);
}
}  // namespace

TEST(Se3, InvertComposesToIdentity)
{
  std::mt19937 rng(1);
  for (int i = 0; i < 100; ++i)
  {
    const Eigen::Isometry3d T = randomPose(rng);
    expectPoseNear(tagloc::compose(T, tagloc::invert(T)), Eigen::Isometry3d::Identity(), 1e-12);
    expectPoseNear(tagloc::invert(T), T.inverse(), 1e-12);
  }
}

TEST(Se3, ComposeIsFrameChaining)
{
  // T_a_b: b is 1 m along a's x and turned 90 deg about z; a point at b's x axis is at a's (1, 1, 0).
  Eigen::Isometry3d T_a_b = tagloc::fromXyzYawPitchRoll(1, 0, 0, M_PI / 2, 0, 0);
  const Eigen::Vector3d p_a = tagloc::compose(T_a_b, Eigen::Isometry3d::Identity()) * Eigen::Vector3d(1, 0, 0);
  EXPECT_NEAR(p_a.x(), 1.0, 1e-12);
  EXPECT_NEAR(p_a.y(), 1.0, 1e-12);
  EXPECT_NEAR(p_a.z(), 0.0, 1e-12);
}

TEST(Se3, QuaternionHasNonNegativeW)
{
  std::mt19937 rng(2);
  for (int i = 0; i < 100; ++i)
  {
    const Eigen::Isometry3d T = randomPose(rng);
    const Eigen::Quaterniond q = tagloc::quaternionOf(T);
    EXPECT_GE(q.w(), 0.0);
    EXPECT_NEAR(q.norm(), 1.0, 1e-12);
    EXPECT_LT((q.toRotationMatrix() - T.linear()).norm(), 1e-12);
  }
}

TEST(Se3, RollPitchYawRoundTrip)
{
  std::mt19937 rng(3);
  std::uniform_real_distribution<double> a(-M_PI, M_PI), p(-1.5, 1.5);
  for (int i = 0; i < 200; ++i)
  {
    const double roll = a(rng), pitch = p(rng), yaw = a(rng);
    const Eigen::Vector3d rpy = tagloc::rollPitchYawOf(tagloc::rotationFromRollPitchYaw(roll, pitch, yaw));
    EXPECT_NEAR(rpy.x(), roll, 1e-9);
    EXPECT_NEAR(rpy.y(), pitch, 1e-9);
    EXPECT_NEAR(rpy.z(), yaw, 1e-9);
  }
}

TEST(Se3, RollPitchYawAxes)
{
  // Yaw turns x toward y; pitch turns x toward -z; roll turns y toward z (REP-103 right-handed).
  EXPECT_LT(
      (tagloc::rotationFromRollPitchYaw(0, 0, M_PI / 2) * Eigen::Vector3d::UnitX() - Eigen::Vector3d::UnitY()).norm(),
      1e-12);
  EXPECT_LT(
      (tagloc::rotationFromRollPitchYaw(0, M_PI / 2, 0) * Eigen::Vector3d::UnitX() + Eigen::Vector3d::UnitZ()).norm(),
      1e-12);
  EXPECT_LT(
      (tagloc::rotationFromRollPitchYaw(M_PI / 2, 0, 0) * Eigen::Vector3d::UnitY() - Eigen::Vector3d::UnitZ()).norm(),
      1e-12);
}

TEST(Se3, GimbalLockStillRoundTripsTheRotation)
{
  const Eigen::Matrix3d R = tagloc::rotationFromRollPitchYaw(0.3, M_PI / 2, -0.2);
  const Eigen::Vector3d rpy = tagloc::rollPitchYawOf(R);
  EXPECT_LT((tagloc::rotationFromRollPitchYaw(rpy.x(), rpy.y(), rpy.z()) - R).norm(), 1e-9);
}

TEST(Se3, DefaultCameraMountIsOpticalFrameLookingForward)
{
  // camera_mount default "0 0 0 -1.5708 0 -1.5708" (x y z yaw pitch roll): optical z forward (= base x),
  // optical x right (= base -y), optical y down (= base -z).
  const Eigen::Isometry3d T_base_cam = tagloc::fromXyzYawPitchRoll(0, 0, 0, -M_PI / 2, 0, -M_PI / 2);
  EXPECT_LT((T_base_cam.linear().col(2) - Eigen::Vector3d::UnitX()).norm(), 1e-12);
  EXPECT_LT((T_base_cam.linear().col(0) + Eigen::Vector3d::UnitY()).norm(), 1e-12);
  EXPECT_LT((T_base_cam.linear().col(1) + Eigen::Vector3d::UnitZ()).norm(), 1e-12);
}

TEST(Se3, RotationAngleIsAccurateNearZeroAndPi)
{
  for (double angle : {0.0, 1e-9, 1e-4, 0.5, M_PI / 2, M_PI - 1e-6, M_PI})
  {
    const Eigen::Matrix3d R = Eigen::AngleAxisd(angle, Eigen::Vector3d(1, 2, 3).normalized()).toRotationMatrix();
    EXPECT_NEAR(tagloc::rotationAngle(R), angle, 1e-12) << angle;
  }
}

TEST(Se3, VectorRoundTrip)
{
  std::mt19937 rng(4);
  for (int i = 0; i < 100; ++i)
  {
    const Eigen::Isometry3d T = randomPose(rng);
    expectPoseNear(tagloc::fromVector(tagloc::toVector(T)), T, 1e-9);
  }
  Vector6d v;
  v << 1, 2, 3, 0, 0, M_PI / 2;
  const Eigen::Isometry3d T = tagloc::fromVector(v);
  EXPECT_LT((T * Eigen::Vector3d::UnitX() - Eigen::Vector3d(1, 3, 3)).norm(), 1e-12);
}

TEST(Se3, AverageOfOneQuaternionIsItself)
{
  const Eigen::Quaterniond q(Eigen::AngleAxisd(0.7, Eigen::Vector3d(0, 1, 1).normalized()));
  const Eigen::Quaterniond m = tagloc::averageQuaternions({q});
  EXPECT_LT(m.angularDistance(q), 1e-12);
}

TEST(Se3, AverageQuaternionsIsSignInvariant)
{
  const Eigen::Quaterniond q(Eigen::AngleAxisd(2.0, Eigen::Vector3d(1, 0, 1).normalized()));
  Eigen::Quaterniond neg = q;
  neg.coeffs() *= -1.0;
  const Eigen::Quaterniond m = tagloc::averageQuaternions({q, neg, q});
  EXPECT_LT(m.angularDistance(q), 1e-12);
}

TEST(Se3, AverageOfSymmetricRotationsIsTheCentre)
{
  // Rotations +a and -a about several axes around a centre average back to the centre.
  const Eigen::Quaterniond centre(Eigen::AngleAxisd(1.0, Eigen::Vector3d(0.2, -0.5, 1).normalized()));
  std::vector<Eigen::Quaterniond> qs;
  for (int i = 0; i < 3; ++i)
  {
    const Eigen::Vector3d axis = Eigen::Matrix3d::Identity().col(i);
    qs.push_back(centre * Eigen::Quaterniond(Eigen::AngleAxisd(0.3, axis)));
    qs.push_back(centre * Eigen::Quaterniond(Eigen::AngleAxisd(-0.3, axis)));
  }
  EXPECT_LT(tagloc::averageQuaternions(qs).angularDistance(centre), 1e-12);
}

TEST(Se3, WeightedAverageFollowsTheWeights)
{
  const Eigen::Quaterniond a = Eigen::Quaterniond::Identity();
  const Eigen::Quaterniond b(Eigen::AngleAxisd(0.2, Eigen::Vector3d::UnitZ()));
  // Weight zero on b: the result is a; equal weights: half way (to first order; exact for two rotations).
  EXPECT_LT(tagloc::averageQuaternions({a, b}, {1.0, 0.0}).angularDistance(a), 1e-12);
  const Eigen::Quaterniond half(Eigen::AngleAxisd(0.1, Eigen::Vector3d::UnitZ()));
  EXPECT_LT(tagloc::averageQuaternions({a, b}, {1.0, 1.0}).angularDistance(half), 1e-12);
}

TEST(Se3, AverageRejectsBadInput)
{
  EXPECT_THROW(tagloc::averageQuaternions({}), std::invalid_argument);
  EXPECT_THROW(tagloc::averageQuaternions({Eigen::Quaterniond::Identity()}, {1.0, 2.0}), std::invalid_argument);
  EXPECT_THROW(tagloc::averageQuaternions({Eigen::Quaterniond::Identity()}, {-1.0}), std::invalid_argument);
  EXPECT_THROW(tagloc::averagePoses({}), std::invalid_argument);
  EXPECT_THROW(tagloc::averagePoses({Eigen::Isometry3d::Identity()}, {0.0}), std::invalid_argument);
}

TEST(Se3, AveragePosesOfNoisySamplesConverges)
{
  std::mt19937 rng(5);
  std::normal_distribution<double> n(0.0, 0.01);
  const Eigen::Isometry3d truth = tagloc::fromXyzYawPitchRoll(1, -2, 0.5, 0.3, -0.2, 2.5);
  std::vector<Eigen::Isometry3d> samples;
  for (int i = 0; i < 2000; ++i)
  {
    Vector6d d;
    d << n(rng), n(rng), n(rng), n(rng), n(rng), n(rng);
    samples.push_back(truth * tagloc::fromVector(d));
  }
  const Eigen::Isometry3d mean = tagloc::averagePoses(samples);
  // Standard error of the mean: 0.01 / sqrt(2000) = 2.2e-4 per axis; 5 sigma bound.
  expectPoseNear(mean, truth, 5 * 0.01 / std::sqrt(2000.0) * std::sqrt(3.0));
  const tagloc::PoseSpread s = tagloc::poseSpread(samples, mean);
  // RMS of a 3-D normal with sigma 0.01 per axis is 0.01 * sqrt(3).
  EXPECT_NEAR(s.translation_std, 0.01 * std::sqrt(3.0), 0.001);
  EXPECT_NEAR(s.rotation_std, 0.01 * std::sqrt(3.0), 0.001);
}

TEST(SE3, AdjointIsTheJacobianOfInverseAndRelativePose)
{
  // Against central differences of the right-perturbed pose algebra, the way se3.h states the identities.
  std::mt19937 rng(41);
  for (int trial = 0; trial < 20; ++trial)
  {
    const Eigen::Isometry3d A = randomPose(rng), B = randomPose(rng);
    const auto inverse = [&](const Vector6d& d)
    { return tagloc::toVector(A * tagloc::invert(A * tagloc::fromVector(d))); };
    const tagloc::Matrix6d G_inv = tagloc::centralDifference<6, 6>(inverse, Vector6d::Zero(), 1e-6);
    EXPECT_LT((G_inv + tagloc::adjoint(A)).cwiseAbs().maxCoeff(), 1e-7) << "trial " << trial;
    const Eigen::Isometry3d X = tagloc::invert(A) * B;
    const auto relative = [&](const Vector6d& d)
    { return tagloc::toVector(tagloc::invert(X) * tagloc::invert(A * tagloc::fromVector(d)) * B); };
    const tagloc::Matrix6d G_rel = tagloc::centralDifference<6, 6>(relative, Vector6d::Zero(), 1e-6);
    EXPECT_LT((G_rel + tagloc::adjoint(tagloc::invert(B) * A)).cwiseAbs().maxCoeff(), 1e-7) << "trial " << trial;
  }
  // Hand-checkable: a pure translation t moves a rotation w about the origin by t x w.
  Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
  T.translation() = Eigen::Vector3d(1.0, 0.0, 0.0);
  Vector6d w;
  w << 0, 0, 0, 0, 0, 1;  // about z
  const Vector6d moved = tagloc::adjoint(T) * w;
  EXPECT_DOUBLE_EQ(moved(1), -1.0);  // (1, 0, 0) x (0, 0, 1) = (0, -1, 0)
  EXPECT_DOUBLE_EQ(moved(5), 1.0);
}

TEST(Numeric, SymmetricInverseTreatsSmallEigenvaluesAsAsked)
{
  const Vector6d l = (Vector6d() << 4.0, 2.0, 1.0, 0.5, 0.25, 1e-14).finished();
  std::mt19937 rng(7);
  const Eigen::Matrix3d R1 = randomPose(rng).linear(), R2 = randomPose(rng).linear();
  tagloc::Matrix6d V = tagloc::Matrix6d::Zero();
  V.topLeftCorner<3, 3>() = R1;
  V.bottomRightCorner<3, 3>() = R2;
  const tagloc::Matrix6d M = V * l.asDiagonal() * V.transpose();
  const auto expect = [&](const Vector6d& f, const tagloc::Matrix6d& got)
  { EXPECT_LT((V * f.asDiagonal() * V.transpose() - got).cwiseAbs().maxCoeff(), 1e-9); };
  EXPECT_FALSE(tagloc::symmetricInverse(M, tagloc::SmallEigenvalues::kFail));
  expect((Vector6d() << 0.25, 0.5, 1.0, 2.0, 4.0, 0.0).finished(),
         *tagloc::symmetricInverse(M, tagloc::SmallEigenvalues::kDrop));
  const auto clamped = tagloc::symmetricInverse(M, tagloc::SmallEigenvalues::kClamp, 1e-3, 0.0, true);
  expect((Vector6d() << 0.5, 1.0 / std::sqrt(2.0), 1.0, std::sqrt(2.0), 2.0, 1.0 / std::sqrt(4e-3)).finished(),
         *clamped);
  EXPECT_EQ((*clamped - clamped->transpose()).cwiseAbs().maxCoeff(), 0.0);  // symmetric exactly
  const auto full = tagloc::symmetricInverse(M + 1e-3 * tagloc::Matrix6d::Identity(), tagloc::SmallEigenvalues::kFail);
  ASSERT_TRUE(full);
  EXPECT_LT(((M + 1e-3 * tagloc::Matrix6d::Identity()) * *full - tagloc::Matrix6d::Identity()).cwiseAbs().maxCoeff(),
            1e-9);
  EXPECT_FALSE(tagloc::symmetricInverse(tagloc::Matrix6d::Zero(), tagloc::SmallEigenvalues::kFail));
}

int main(int argc, char** argv)
{
  ::testing::InitGoogleTest(&argc, argv);
  return RUN_ALL_TESTS();
}
