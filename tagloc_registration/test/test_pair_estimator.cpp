#include <gtest/gtest.h>

#include <iostream>
#include <random>

#include "synthetic.h"
#include "tagloc_localisation/tag_graph.h"
#include "tagloc_registration/pair_estimator.h"

namespace tagloc
{
namespace
{
constexpr double kSize = 0.224;

struct Pair
{
  Eigen::Isometry3d T_world_parent;
  Eigen::Isometry3d T_world_child;
  Eigen::Isometry3d truth() const
  {
    return invert(T_world_parent) * T_world_child;
  }
};

Pair wallPair()
{
  const auto tags = test::ringOfTags();
  return {tags[3], tags[4]};
}

TagObservation observe(const Eigen::Isometry3d& T_cam_tag, double sigma = 0.0, unsigned seed = 1)
{
  std::mt19937 rng(seed);
  const CameraModel camera = test::labCamera();
  return *estimateTagPose(test::project(7, T_cam_tag, kSize, camera, sigma, rng), kSize, camera);
}

/// A tag facing the camera (tag +z toward it), turned by `turn` about its own y axis.
Eigen::Isometry3d frontal(double distance, double turn = 0.5)
{
  Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
  T.linear() = (Eigen::AngleAxisd(M_PI, Eigen::Vector3d::UnitX()) * Eigen::AngleAxisd(turn, Eigen::Vector3d::UnitY()))
                   .toRotationMatrix();
  T.translation() = Eigen::Vector3d(0.05, -0.02, distance);
  return T;
}

TEST(Gates, PassesAGoodView)
{
  const CameraModel camera = test::labCamera();
  EXPECT_EQ(checkGates(observe(frontal(1.5), 0.2), camera, QualityGates()), GateResult::kPass);
}

TEST(Gates, EachGateRejects)
{
  const CameraModel camera = test::labCamera();
  const QualityGates gates;
  TagObservation o = observe(frontal(1.5), 0.2);

  TagObservation h = o;
  h.detection.hamming = 1;
  EXPECT_EQ(checkGates(h, camera, gates), GateResult::kHamming);

  TagObservation m = o;
  m.detection.decision_margin = 10.0;
  EXPECT_EQ(checkGates(m, camera, gates), GateResult::kDecisionMargin);

  // A corner moved by 8 px: no rigid pose explains it.
  std::mt19937 rng(3);
  Detection bad = test::project(7, frontal(1.5), kSize, camera, 0.0, rng);
  bad.corners[2] += Eigen::Vector2d(8.0, -6.0);
  EXPECT_EQ(checkGates(*estimateTagPose(bad, kSize, camera), camera, gates), GateResult::kReprojectionError);

  // The default (1.0) keeps ambiguous views; a lower limit rejects them.
  TagObservation a = o;
  a.ambiguity_ratio = 0.99;
  EXPECT_EQ(checkGates(a, camera, gates), GateResult::kPass);
  QualityGates strict = gates;
  strict.max_ambiguity_ratio = 0.95;
  EXPECT_EQ(checkGates(a, camera, strict), GateResult::kAmbiguity);

  const Eigen::Isometry3d oblique = frontal(1.5, 1.35);
  const TagObservation ob = observe(oblique);
  EXPECT_GT(ob.viewing_angle, gates.max_viewing_angle);
  EXPECT_EQ(checkGates(ob, camera, gates), GateResult::kViewingAngle);

  QualityGates near = gates;
  near.max_distance = 1.0;
  EXPECT_EQ(checkGates(o, camera, near), GateResult::kDistance);
  near.max_distance = 6.0;
  near.min_distance = 2.0;
  EXPECT_EQ(checkGates(o, camera, near), GateResult::kDistance);

  // A tag cut by the image edge: corners outside the image (or within the border).
  Eigen::Isometry3d edge = frontal(1.0);
  edge.translation().x() = 1.20;  // centre near u = 1273 px
  const TagObservation e = observe(edge);
  EXPECT_EQ(checkGates(e, camera, gates), GateResult::kOutsideImage);
}

TEST(Gates, DescribesThresholds)
{
  QualityGates g;
  EXPECT_EQ(describeGate(GateResult::kReprojectionError, g), "reprojection error > 1.50 px");
  EXPECT_EQ(describeGate(GateResult::kViewingAngle, g), "viewing angle > 70.0 deg");
}

TEST(PairEstimator, NoiseFreeFramesGiveTheTruth)
{
  const Pair p = wallPair();
  std::mt19937 rng(11);
  const auto frames = test::dwell(3, p.T_world_parent, 4, p.T_world_child, 15, kSize, test::labCamera(), 0.0, rng);
  ASSERT_EQ(frames.size(), 15u);
  PairEstimatorParams params;
  params.corner_sigma = 0.2;
  const PairEstimate est = estimatePair(frames, params);
  ASSERT_TRUE(est.ok) << est.error;
  EXPECT_EQ(est.frames_used, 15u);
  EXPECT_LT((est.T_parent_child.translation() - p.truth().translation()).norm(), 1e-6);
  EXPECT_LT(rotationDistance(est.T_parent_child, p.truth()), 1e-6);
  EXPECT_LT(est.spread.translation_std, 1e-6);
}

TEST(PairEstimator, ErrorMatchesTheCramerRaoBound)
{
  // Monte Carlo over seeded dwells: the RMS error of the averaged pair is close to the bound computed from the
  // known corner noise (the averaging estimator is near-efficient here), never far below it.
  const Pair p = wallPair();
  const CameraModel camera = test::labCamera();
  const double sigma = 0.3;
  PairEstimatorParams params;
  params.corner_sigma = sigma;
  double sum_t = 0.0, sum_r = 0.0, bound_t = 0.0, bound_r = 0.0;
  const int trials = 40;
  for (int trial = 0; trial < trials; ++trial)
  {
    std::mt19937 rng(100 + trial);
    const auto frames = test::dwell(3, p.T_world_parent, 4, p.T_world_child, 15, kSize, camera, sigma, rng);
    const PairEstimate est = estimatePair(frames, params);
    ASSERT_TRUE(est.ok) << est.error;
    const Vector6d e = toVector(invert(p.truth()) * est.T_parent_child);
    sum_t += e.head<3>().squaredNorm();
    sum_r += e.tail<3>().squaredNorm();
    bound_t += est.bound_translation * est.bound_translation;
    bound_r += est.bound_rotation * est.bound_rotation;
  }
  const double rms_t = std::sqrt(sum_t / trials), rms_r = std::sqrt(sum_r / trials);
  const double b_t = std::sqrt(bound_t / trials), b_r = std::sqrt(bound_r / trials);
  std::cout << "[ figures  ] " << trials << " dwells of 15 frames, corner sigma " << sigma << " px: RMS error "
            << rms_t * 100.0 << " cm / " << rms_r * 180.0 / M_PI << " deg, Cramer-Rao bound " << b_t * 100.0 << " cm / "
            << b_r * 180.0 / M_PI << " deg\n";
  EXPECT_GT(b_t, 1e-5);
  EXPECT_GT(rms_t, 0.7 * b_t);
  EXPECT_LT(rms_t, 1.6 * b_t);
  EXPECT_GT(rms_r, 0.7 * b_r);
  EXPECT_LT(rms_r, 1.6 * b_r);
}

TEST(PairEstimator, EstimatesTheCornerNoise)
{
  const Pair p = wallPair();
  std::mt19937 rng(5);
  const auto frames = test::dwell(3, p.T_world_parent, 4, p.T_world_child, 60, kSize, test::labCamera(), 0.5, rng);
  const PairEstimate est = estimatePair(frames, PairEstimatorParams());
  ASSERT_TRUE(est.ok) << est.error;
  EXPECT_NEAR(est.corner_sigma, 0.5, 0.1);
}

TEST(PairEstimator, RejectsOutlierFrames)
{
  const Pair p = wallPair();
  const CameraModel camera = test::labCamera();
  std::mt19937 rng(21);
  auto frames = test::dwell(3, p.T_world_parent, 4, p.T_world_child, 15, kSize, camera, 0.2, rng);
  ASSERT_EQ(frames.size(), 15u);
  // Three frames where the child's pose is off by 30 cm (e.g. a detection on a blurred frame), one by 29 deg.
  for (int k : {2, 7, 11})
  {
    frames[k].child.T_cam_tag.translation() += Eigen::Vector3d(0.3, 0.0, 0.0);
    frames[k].child.T_cam_tag_alt = frames[k].child.T_cam_tag;
  }
  frames[5].parent.T_cam_tag.linear() =
      frames[5].parent.T_cam_tag.linear() * Eigen::AngleAxisd(0.5, Eigen::Vector3d::UnitX()).toRotationMatrix();
  frames[5].parent.T_cam_tag_alt = frames[5].parent.T_cam_tag;
  const PairEstimate est = estimatePair(frames, PairEstimatorParams());
  ASSERT_TRUE(est.ok) << est.error;
  EXPECT_EQ(est.frames_used, 11u);
  for (int k : {2, 5, 7, 11})
  {
    EXPECT_FALSE(est.inlier[k]) << k;
  }
  EXPECT_LT((est.T_parent_child.translation() - p.truth().translation()).norm(), 4.0 * est.bound_translation);
  EXPECT_LT(rotationDistance(est.T_parent_child, p.truth()), 4.0 * est.bound_rotation);
}

TEST(PairEstimator, UsesTheOtherPlanarSolutionWhenTheBestOneFlipped)
{
  // Four frames where the best planar solution of the child is the wrong (flipped-tilt) one: the consensus of the
  // frames picks the alternative for them.
  const Pair p = wallPair();
  const CameraModel camera = test::labCamera();
  std::mt19937 rng(31);
  auto frames = test::dwell(3, p.T_world_parent, 4, p.T_world_child, 15, kSize, camera, 0.2, rng);
  ASSERT_EQ(frames.size(), 15u);
  int flipped = 0;
  for (int k : {0, 4, 9, 13})
  {
    TagObservation& c = frames[k].child;
    ASSERT_TRUE(std::isfinite(c.reprojection_error_alt));
    if (rotationDistance(c.T_cam_tag, c.T_cam_tag_alt) < 0.05)
    {
      continue;  // not a distinct alternative in this view
    }
    std::swap(c.T_cam_tag, c.T_cam_tag_alt);
    std::swap(c.reprojection_error, c.reprojection_error_alt);
    c.reprojection_error_alt = std::max(c.reprojection_error_alt, c.reprojection_error);
    ++flipped;
  }
  ASSERT_GT(flipped, 0);
  const PairEstimate est = estimatePair(frames, PairEstimatorParams());
  ASSERT_TRUE(est.ok) << est.error;
  EXPECT_EQ(est.alternative_solutions_used, static_cast<unsigned>(flipped));
  EXPECT_EQ(est.frames_used, 15u);
  EXPECT_LT((est.T_parent_child.translation() - p.truth().translation()).norm(), 4.0 * est.bound_translation);
  EXPECT_LT(rotationDistance(est.T_parent_child, p.truth()), 4.0 * est.bound_rotation);
}

TEST(PairEstimator, FailsOnInconsistentViews)
{
  // Half of the frames see the child 40 cm elsewhere (a tag moved): no majority, failure says what to do.
  const Pair p = wallPair();
  const CameraModel camera = test::labCamera();
  std::mt19937 rng(41);
  auto frames = test::dwell(3, p.T_world_parent, 4, p.T_world_child, 16, kSize, camera, 0.2, rng);
  for (std::size_t k = 0; k < frames.size(); k += 2)
  {
    frames[k].child.T_cam_tag.translation() += Eigen::Vector3d(0.0, 0.4, 0.0);
    frames[k].child.T_cam_tag_alt = frames[k].child.T_cam_tag;
  }
  const PairEstimate est = estimatePair(frames, PairEstimatorParams());
  EXPECT_FALSE(est.ok);
  EXPECT_NE(est.error.find("call again"), std::string::npos) << est.error;
}

TEST(PairEstimator, FailsOnTooLargeASpread)
{
  const Pair p = wallPair();
  std::mt19937 rng(51);
  const auto frames = test::dwell(3, p.T_world_parent, 4, p.T_world_child, 15, kSize, test::labCamera(), 1.5, rng);
  PairEstimatorParams params;
  params.max_translation_std = 0.005;
  const PairEstimate est = estimatePair(frames, params);
  EXPECT_FALSE(est.ok);
  EXPECT_NE(est.error.find("spread"), std::string::npos) << est.error;
}

TEST(PairEstimator, NoFrames)
{
  const PairEstimate est = estimatePair({}, PairEstimatorParams());
  EXPECT_FALSE(est.ok);
  EXPECT_FALSE(est.error.empty());
}

TEST(CramerRao, RelativeCovarianceOfIdenticalTagsAddsUp)
{
  // Parent = camera frame (identity pose with a covariance), child at identity too: T_parent_child = I, and the
  // covariance is the sum of both (the parent's enters with a minus sign).
  Matrix6d cp = Matrix6d::Identity() * 1e-4, cc = Matrix6d::Identity() * 2e-4;
  const Matrix6d c = relativePoseCovariance(Eigen::Isometry3d::Identity(), cp, Eigen::Isometry3d::Identity(), cc);
  EXPECT_TRUE(c.isApprox(Matrix6d::Identity() * 3e-4, 1e-6)) << c;
}

TEST(CramerRao, InformationGrowsCloser)
{
  const CameraModel camera = test::labCamera();
  const Matrix6d near = tagPoseInformation(frontal(1.0, 0.0), kSize, camera, 0.3);
  const Matrix6d far = tagPoseInformation(frontal(3.0, 0.0), kSize, camera, 0.3);
  EXPECT_GT(near(2, 2), 50.0 * far(2, 2));  // depth information falls off as 1/d^4 (3^4 = 81)
}

}  // namespace
}  // namespace tagloc
