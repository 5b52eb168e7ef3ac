// Tests of the per-image pose estimators (fused and best_tag) on corners projected from known poses through known
// cameras, with seeded corner noise. No rendering, no ROS.
#include <gtest/gtest.h>

#include <cmath>
#include <random>

#include "tagloc_localisation/fused_pose.h"
#include "tagloc_localisation/numeric.h"
#include "tagloc_localisation/se3.h"

namespace tagloc
{
namespace
{
constexpr double kPi = 3.14159265358979323846;
constexpr double kSize = 0.224;

/// Image up of the test cameras: the tags' wall is the plane z = 0, so world y is up (tagloc::lookAt's up).
const Eigen::Vector3d kUp = Eigen::Vector3d::UnitY();

/// A lab-like map: tags 0-4 on the wall z = 0 (facing +z), tag 5 on the floor-side wall x = -1.5 (facing +x).
TagMap labMap()
{
  TagMap map;
  const double xs[5] = {0.0, 0.8, 1.6, -0.7, 0.9};
  const double ys[5] = {0.0, 0.1, -0.2, 0.5, 0.9};
  for (int i = 0; i < 5; ++i)
  {
    MapTag t;
    t.id = i;
    t.size = kSize;
    t.T_world_tag.translation() = Eigen::Vector3d(xs[i], ys[i], 0.0);
    map.tags[i] = t;
  }
  MapTag side;
  side.id = 5;
  side.size = kSize;
  side.T_world_tag.linear() = Eigen::AngleAxisd(kPi / 2, Eigen::Vector3d::UnitY()).toRotationMatrix();
  side.T_world_tag.translation() = Eigen::Vector3d(-1.5, 0.2, 1.0);
  map.tags[5] = side;
  return map;
}

CameraModel labCamera()
{
  return CameraModel::pinhole(1280, 720, 523.9381, 523.9381, 643.8251, 340.0925);
}

Eigen::Isometry3d mount()
{
  return fromXyzYawPitchRoll(0.2, 0.0, 0.1, -1.5708, 0.0, -1.5708);
}

/// Observations of the tags of `truth` (pose placement) seen from T_world_cam, corners + N(0, sigma) noise;
/// the map passed to the estimator may differ from `truth` (moved tags). Tags not 5 px inside the image are skipped.
std::vector<TagObservation> observe(const TagMap& truth, const std::vector<int>& ids,
                                    const Eigen::Isometry3d& T_world_cam, const CameraModel& camera, double sigma,
                                    std::mt19937* rng)
{
  std::normal_distribution<double> noise(0.0, 1.0);
  std::vector<TagObservation> out;
  const Eigen::Isometry3d T_cam_world = invert(T_world_cam);
  for (int id : ids)
  {
    const MapTag& tag = truth.tags.at(id);
    Detection d;
    d.id = id;
    d.decision_margin = 100.0;
    bool inside = true;
    const auto corners = tagCornersInTagFrame(tag.size);
    for (int k = 0; k < 4; ++k)
    {
      const Eigen::Vector3d p = T_cam_world * tag.T_world_tag * corners[k];
      if (p.z() <= 0.0)
      {
        inside = false;
        break;
      }
      d.corners[k] = camera.project(p) + sigma * Eigen::Vector2d(noise(*rng), noise(*rng));
      // 5 px from the border: a detector finds no reliable corner nearer (and the estimator's gate is 3 px).
      inside = inside && d.corners[k].x() >= 5 && d.corners[k].y() >= 5 && d.corners[k].x() <= camera.width() - 6 &&
               d.corners[k].y() <= camera.height() - 6;
    }
    if (!inside)
    {
      continue;
    }
    d.center = 0.25 * (d.corners[0] + d.corners[1] + d.corners[2] + d.corners[3]);
    const auto obs = estimateTagPose(d, tag.size, camera);
    if (obs)
    {
      out.push_back(*obs);
    }
  }
  return out;
}

LocaliserParams params(Estimator e, double sigma = 0.5)
{
  LocaliserParams p;
  p.estimator = e;
  p.corner_sigma_px = sigma;
  p.max_alternative_probability = 1.0;  // every pose published: these tests check the mixture's covariance too
  return p;
}

double translationError(const Eigen::Isometry3d& a, const Eigen::Isometry3d& b)
{
  return (a.translation() - b.translation()).norm();
}

TEST(FusedPose, EstimatorNames)
{
  Estimator e = Estimator::kBestTag;
  EXPECT_TRUE(parseEstimator("fused", &e));
  EXPECT_EQ(e, Estimator::kFused);
  EXPECT_TRUE(parseEstimator("best_tag", &e));
  EXPECT_EQ(e, Estimator::kBestTag);
  EXPECT_FALSE(parseEstimator("Fused", &e));
  EXPECT_STREQ(estimatorName(Estimator::kFused), "fused");
  EXPECT_STREQ(estimatorName(Estimator::kBestTag), "best_tag");
}

TEST(FusedPose, PoseErrorAndNeesByHand)
{
  Eigen::Isometry3d est = Eigen::Isometry3d::Identity();
  est.linear() = Eigen::AngleAxisd(0.3, Eigen::Vector3d::UnitZ()).toRotationMatrix();
  est.translation() = Eigen::Vector3d(1, 2, 3);
  Eigen::Isometry3d truth = est;
  truth.translation() += Eigen::Vector3d(0.01, -0.02, 0.0);
  // R_true = Exp(dtheta) R_est with dtheta = 0.001 about world X (a fixed axis).
  truth.linear() = Eigen::AngleAxisd(0.001, Eigen::Vector3d::UnitX()).toRotationMatrix() * est.linear();
  const Vector6d e = poseError(truth, est);
  EXPECT_NEAR(e[0], 0.01, 1e-12);
  EXPECT_NEAR(e[1], -0.02, 1e-12);
  EXPECT_NEAR(e[2], 0.0, 1e-12);
  EXPECT_NEAR(e[3], 0.001, 1e-12);
  EXPECT_NEAR(e[4], 0.0, 1e-12);
  EXPECT_NEAR(e[5], 0.0, 1e-12);
  Matrix6d C = Matrix6d::Identity() * 1e-4;
  EXPECT_NEAR(nees(e, C), (0.01 * 0.01 + 0.02 * 0.02 + 0.001 * 0.001) / 1e-4, 1e-9);
  EXPECT_TRUE(std::isinf(nees(e, Matrix6d::Zero())));
}

TEST(FusedPose, ExactCornersGiveExactPose)
{
  const TagMap map = labMap();
  const CameraModel camera = labCamera();
  std::mt19937 rng(1);
  const Eigen::Isometry3d T_world_cam = lookAt({0.4, 0.3, 2.2}, {0.5, 0.1, 0.0}, kUp);
  const Eigen::Isometry3d T_world_base = T_world_cam * invert(mount());
  const auto obs = observe(map, {0, 1, 2, 3, 4, 5}, T_world_cam, camera, 0.0, &rng);
  ASSERT_GE(obs.size(), 4u);
  for (const Estimator e : {Estimator::kFused, Estimator::kBestTag})
  {
    Localiser loc(params(e));
    const PoseEstimate est = loc.estimate(obs, map, camera, mount(), 0.0);
    ASSERT_TRUE(est.valid) << est.message;
    EXPECT_LT(translationError(est.T_world_base, T_world_base), 1e-6) << estimatorName(e);
    EXPECT_LT(rotationDistance(est.T_world_base, T_world_base), 1e-6) << estimatorName(e);
    EXPECT_LT(translationError(est.T_world_cam, T_world_cam), 1e-6);
    EXPECT_EQ(est.num_used, e == Estimator::kFused ? static_cast<int>(obs.size()) : 1);
    EXPECT_LT(est.rms_px, 1e-4);
    // A real covariance: symmetric positive definite.
    EXPECT_LT((est.covariance - est.covariance.transpose()).norm(), 1e-15);
    EXPECT_EQ(Eigen::LLT<Matrix6d>(est.covariance).info(), Eigen::Success);
  }
}

TEST(FusedPose, BestTagIsEq6WithEq5)
{
  const TagMap map = labMap();
  const CameraModel camera = labCamera();
  std::mt19937 rng(2);
  const Eigen::Isometry3d T_world_cam = lookAt({0.4, 0.3, 2.2}, {0.5, 0.1, 0.0}, kUp);
  const auto obs = observe(map, {0, 1, 2, 3, 4}, T_world_cam, camera, 0.5, &rng);
  ASSERT_GE(obs.size(), 3u);
  Localiser loc(params(Estimator::kBestTag));
  const PoseEstimate est = loc.estimate(obs, map, camera, mount(), 0.0);
  ASSERT_TRUE(est.valid);
  const int best = mostReliableTag(obs);
  const Eigen::Isometry3d expected =
      vehiclePoseFromTag(map.tags.at(obs[best].detection.id).T_world_tag, obs[best].T_cam_tag, mount());
  EXPECT_LT(translationError(est.T_world_base, expected), 1e-12);
  EXPECT_LT(rotationDistance(est.T_world_base, expected), 1e-12);
  EXPECT_EQ(est.initial_tag, obs[best].detection.id);
  for (std::size_t i = 0; i < obs.size(); ++i)
  {
    EXPECT_EQ(est.tags[i].status, static_cast<int>(i) == best ? TagStatus::kUsed : TagStatus::kNotChosen);
  }
}

TEST(FusedPose, TagsNotInTheMapAreReportedAndNeverUsed)
{
  TagMap map = labMap();
  TagMap truth = map;
  MapTag stranger = map.tags.at(1);
  stranger.id = 42;
  stranger.T_world_tag.translation() += Eigen::Vector3d(0.1, 0.3, 0.05);
  truth.tags[42] = stranger;
  const CameraModel camera = labCamera();
  const Eigen::Isometry3d T_world_cam = lookAt({0.4, 0.3, 2.2}, {0.5, 0.1, 0.0}, kUp);
  std::mt19937 rng(3);
  const auto with = observe(truth, {0, 1, 2, 42}, T_world_cam, camera, 0.5, &rng);
  ASSERT_EQ(with.size(), 4u);
  const std::vector<TagObservation> without(with.begin(), with.begin() + 3);
  for (const Estimator e : {Estimator::kFused, Estimator::kBestTag})
  {
    Localiser a(params(e)), b(params(e));
    const PoseEstimate pa = a.estimate(with, map, camera, mount(), 0.0);
    const PoseEstimate pb = b.estimate(without, map, camera, mount(), 0.0);
    ASSERT_TRUE(pa.valid && pb.valid);
    EXPECT_EQ(pa.tags[3].id, 42);
    EXPECT_EQ(pa.tags[3].status, TagStatus::kNotInMap);
    EXPECT_LT(translationError(pa.T_world_base, pb.T_world_base), 1e-12);
    EXPECT_LT((pa.covariance - pb.covariance).norm(), 1e-12 * pb.covariance.norm());
  }
  // Only unknown tags: no pose.
  Localiser loc(params(Estimator::kFused));
  const PoseEstimate none = loc.estimate({with[3]}, map, camera, mount(), 0.0);
  EXPECT_FALSE(none.valid);
  EXPECT_FALSE(none.message.empty());
  const PoseEstimate empty = loc.estimate({}, map, camera, mount(), 0.0);
  EXPECT_FALSE(empty.valid);
}

TEST(FusedPose, QualityGates)
{
  const TagMap map = labMap();
  const CameraModel camera = labCamera();
  std::mt19937 rng(4);
  const Eigen::Isometry3d T_world_cam = lookAt({0.4, 0.3, 2.2}, {0.5, 0.1, 0.0}, kUp);
  auto obs = observe(map, {0, 1, 2}, T_world_cam, camera, 0.3, &rng);
  ASSERT_EQ(obs.size(), 3u);
  obs[1].detection.decision_margin = 5.0;
  LocaliserParams p = params(Estimator::kFused);
  p.min_decision_margin = 20.0;
  Localiser loc(p);
  const PoseEstimate est = loc.estimate(obs, map, camera, mount(), 0.0);
  ASSERT_TRUE(est.valid);
  EXPECT_EQ(est.tags[1].status, TagStatus::kGated);
  EXPECT_NE(est.tags[1].reason.find("decision margin"), std::string::npos);
  EXPECT_EQ(est.num_used, 2);
  // A tag touching the image border is not used.
  auto cut = obs;
  cut[2].detection.corners[1].x() = camera.width() - 2.0;
  const PoseEstimate est_cut = loc.estimate(cut, map, camera, mount(), 0.0);
  EXPECT_EQ(est_cut.tags[2].status, TagStatus::kGated);
  EXPECT_NE(est_cut.tags[2].reason.find("border"), std::string::npos);
  // A pose computed with a size other than the map's is not used.
  auto wrong = obs;
  wrong[0].size = 0.15;
  const PoseEstimate est2 = loc.estimate(wrong, map, camera, mount(), 0.0);
  EXPECT_EQ(est2.tags[0].status, TagStatus::kGated);
}

/// Accumulated error statistics over seeded random views.
struct Stats
{
  double sum_sq_t = 0.0, sum_sq_r = 0.0, max_t = 0.0, sum_nees = 0.0, sum_var_t = 0.0, sum_var_r = 0.0;
  int n = 0, flips = 0;
  void add(const PoseEstimate& est, const Eigen::Isometry3d& truth)
  {
    const double et = translationError(est.T_world_base, truth);
    const double er = rotationDistance(est.T_world_base, truth);
    if (er > 10.0 * kPi / 180.0)
    {
      ++flips;
    }
    sum_sq_t += et * et;
    sum_sq_r += er * er;
    max_t = std::max(max_t, et);
    sum_nees += nees(poseError(truth, est.T_world_base), est.covariance);
    sum_var_t += est.covariance.topLeftCorner<3, 3>().trace();
    sum_var_r += est.covariance.bottomRightCorner<3, 3>().trace();
    ++n;
  }
  double rmsT() const
  {
    return std::sqrt(sum_sq_t / n);
  }
  double rmsR() const
  {
    return std::sqrt(sum_sq_r / n);
  }
  double meanNees() const
  {
    return sum_nees / n;
  }
  /// RMS errors the covariances predict (Cramer-Rao bound of the corner-noise model).
  double predictedT() const
  {
    return std::sqrt(sum_var_t / n);
  }
  double predictedR() const
  {
    return std::sqrt(sum_var_r / n);
  }
};

/// A random camera 1.2-3 m in front of the wall looking near target.
Eigen::Isometry3d randomView(std::mt19937* rng, const Eigen::Vector3d& target, double dmin = 1.2, double dmax = 3.0)
{
  std::uniform_real_distribution<double> u(-1.0, 1.0), d(dmin, dmax);
  const double dist = d(*rng);
  const Eigen::Vector3d dir = Eigen::Vector3d(0.5 * u(*rng), 0.3 * u(*rng), 1.0).normalized();
  const Eigen::Vector3d jitter(0.15 * u(*rng), 0.15 * u(*rng), 0.0);
  Eigen::Isometry3d T = lookAt(target + dist * dir, target + jitter, kUp);
  T.linear() = T.linear() * Eigen::AngleAxisd(0.2 * u(*rng), Eigen::Vector3d::UnitZ()).toRotationMatrix();
  return T;
}

TEST(FusedPose, FusedBeatsBestTagAndCovarianceIsConsistent)
{
  const TagMap map = labMap();
  const CameraModel camera = labCamera();
  const double sigma = 0.5;
  std::mt19937 rng(5);
  Stats fused, best;
  for (int trial = 0; trial < 400; ++trial)
  {
    const Eigen::Isometry3d T_world_cam = randomView(&rng, {0.5, 0.2, 0.0});
    const Eigen::Isometry3d truth = T_world_cam * invert(mount());
    const auto obs = observe(map, {0, 1, 2, 3, 4}, T_world_cam, camera, sigma, &rng);
    if (obs.size() < 3)
    {
      continue;
    }
    Localiser lf(params(Estimator::kFused, sigma)), lb(params(Estimator::kBestTag, sigma));
    const PoseEstimate ef = lf.estimate(obs, map, camera, mount(), 0.0);
    const PoseEstimate eb = lb.estimate(obs, map, camera, mount(), 0.0);
    ASSERT_TRUE(ef.valid && eb.valid);
    EXPECT_EQ(ef.num_used, static_cast<int>(obs.size()));
    fused.add(ef, truth);
    best.add(eb, truth);
  }
  ASSERT_GT(fused.n, 200);
  EXPECT_EQ(fused.flips, 0);
  EXPECT_LT(fused.rmsT(), 0.5 * best.rmsT());
  // The errors are those the corner noise allows (the covariance's prediction), within 15 %.
  EXPECT_NEAR(fused.rmsT() / fused.predictedT(), 1.0, 0.15);
  EXPECT_NEAR(fused.rmsR() / fused.predictedR(), 1.0, 0.15);
  // NEES of a consistent 6-dof estimate averages 6; the standard error of the mean of n chi-square(6) is
  // sqrt(12 / n) (< 0.25 here), so [5, 7] is a 4-sigma band.
  EXPECT_GT(fused.meanNees(), 5.0);
  EXPECT_LT(fused.meanNees(), 7.0);
  std::cout << "multi-tag: fused rms " << fused.rmsT() * 1000 << " mm (predicted " << fused.predictedT() * 1000 << ") "
            << fused.rmsR() * 180 / kPi << " deg (predicted " << fused.predictedR() * 180 / kPi << ") NEES "
            << fused.meanNees() << " (n " << fused.n << "); best_tag rms " << best.rmsT() * 1000 << " mm "
            << best.rmsR() * 180 / kPi << " deg NEES " << best.meanNees() << " flips " << best.flips << std::endl;
}

TEST(FusedPose, SingleTagCovarianceIsConsistent)
{
  const TagMap map = labMap();
  const CameraModel camera = labCamera();
  const double sigma = 0.5;
  std::mt19937 rng(6);
  Stats fused, best;
  for (int trial = 0; trial < 600; ++trial)
  {
    // 1-2 m from tag 0, moderately oblique: unambiguous single-tag views.
    const Eigen::Isometry3d T_world_cam = randomView(&rng, {0.0, 0.0, 0.0}, 1.0, 2.0);
    const Eigen::Isometry3d truth = T_world_cam * invert(mount());
    const auto obs = observe(map, {0}, T_world_cam, camera, sigma, &rng);
    if (obs.size() != 1 || obs[0].viewing_angle < 0.35)
    {
      continue;
    }
    Localiser lf(params(Estimator::kFused, sigma)), lb(params(Estimator::kBestTag, sigma));
    const PoseEstimate ef = lf.estimate(obs, map, camera, mount(), 0.0);
    const PoseEstimate eb = lb.estimate(obs, map, camera, mount(), 0.0);
    ASSERT_TRUE(ef.valid && eb.valid);
    fused.add(ef, truth);
    best.add(eb, truth);
  }
  ASSERT_GT(fused.n, 200);
  EXPECT_EQ(fused.flips, 0);
  EXPECT_GT(fused.meanNees(), 5.0);
  EXPECT_LT(fused.meanNees(), 7.0);
  EXPECT_GT(best.meanNees(), 5.0);
  EXPECT_LT(best.meanNees(), 7.0);
  std::cout << "single tag: fused rms " << fused.rmsT() * 1000 << " mm NEES " << fused.meanNees() << "; best_tag rms "
            << best.rmsT() * 1000 << " mm NEES " << best.meanNees() << " (n " << fused.n << ")" << std::endl;
}

TEST(FusedPose, DistortedCameraAccuracyAndConsistency)
{
  const TagMap map = labMap();
  std::string error;
  const auto camera = CameraModel::create(1280, 720, {523.9, 0, 643.8, 0, 523.9, 340.1, 0, 0, 1}, "plumb_bob",
                                          {-0.28, 0.09, 0.0005, -0.0003, -0.012}, &error);
  ASSERT_TRUE(camera) << error;
  const double sigma = 0.5;
  std::mt19937 rng(7);
  Stats fused;
  for (int trial = 0; trial < 300; ++trial)
  {
    const Eigen::Isometry3d T_world_cam = randomView(&rng, {0.5, 0.2, 0.0});
    const Eigen::Isometry3d truth = T_world_cam * invert(mount());
    const auto obs = observe(map, {0, 1, 2, 3, 4}, T_world_cam, *camera, sigma, &rng);
    if (obs.size() < 2)
    {
      continue;
    }
    Localiser lf(params(Estimator::kFused, sigma));
    const PoseEstimate ef = lf.estimate(obs, map, *camera, mount(), 0.0);
    ASSERT_TRUE(ef.valid);
    fused.add(ef, truth);
  }
  ASSERT_GT(fused.n, 150);
  EXPECT_EQ(fused.flips, 0);
  EXPECT_NEAR(fused.rmsT() / fused.predictedT(), 1.0, 0.15);
  EXPECT_GT(fused.meanNees(), 5.0);
  EXPECT_LT(fused.meanNees(), 7.0);
}

TEST(FusedPose, CovarianceIsExpressedInTheWorldFrame)
{
  // Whatever the camera mount, the same image constrains the camera's pose the same way. With rotation errors about
  // the world's fixed axes (R_true = Exp(dtheta) R_est), the rotation block is the same for every mount, and the
  // camera position covariance, from dp_cam = dp_base - [R_world_base t_base_cam]x dtheta, too. With body-axis
  // rotations or positions in the base frame neither would hold.
  const TagMap map = labMap();
  const CameraModel camera = labCamera();
  const Eigen::Isometry3d T_world_cam = lookAt({0.3, 0.2, 2.5}, {0.4, 0.1, 0.0}, kUp);
  std::mt19937 rng(8);
  const auto obs = observe(map, {0, 1}, T_world_cam, camera, 0.0, &rng);
  ASSERT_EQ(obs.size(), 2u);
  std::vector<Matrix6d> cam_covariances;
  for (const Eigen::Isometry3d& T_base_cam :
       {mount(), fromXyzYawPitchRoll(0.5, -0.3, 0.2, 0.4, -0.3, 1.2), fromXyzYawPitchRoll(-1, 2, 0, 2.0, 0.1, 0.0)})
  {
    const Eigen::Isometry3d T_world_base = T_world_cam * invert(T_base_cam);
    const auto cov = poseCovariance(T_world_base, T_base_cam, camera, {map.tags.at(0), map.tags.at(1)},
                                    {obs[0].detection, obs[1].detection}, 0.5);
    ASSERT_TRUE(cov);
    const Eigen::Vector3d r = T_world_base.linear() * T_base_cam.translation();
    Eigen::Matrix3d rx;
    rx << 0, -r.z(), r.y(), r.z(), 0, -r.x(), -r.y(), r.x(), 0;
    Matrix6d A = Matrix6d::Identity();
    A.topRightCorner<3, 3>() = -rx;
    cam_covariances.push_back(A * *cov * A.transpose());
  }
  for (std::size_t i = 1; i < cam_covariances.size(); ++i)
  {
    EXPECT_LT((cam_covariances[i] - cam_covariances[0]).norm(), 1e-6 * cam_covariances[0].norm()) << i;
  }
  // Head-on, the rotation about the line of sight (world z) is far better determined than the tilts.
  const Matrix6d& c = cam_covariances[0];
  EXPECT_LT(c(5, 5), 0.2 * c(3, 3));
  EXPECT_LT(c(5, 5), 0.2 * c(4, 4));
}

/// A seeded camera 2.6-3.6 m from tag 0, 12-25 degrees off its normal, drifting 1 cm per frame: a far single-tag
/// view whose two planar solutions are distinct minima that one image often cannot tell apart. Returns the camera
/// poses of `frames` images.
std::vector<Eigen::Isometry3d> farSingleTagStreak(std::mt19937* rng, int frames, double min_angle_deg = 12.0,
                                                  double max_angle_deg = 25.0)
{
  std::uniform_real_distribution<double> u(-1.0, 1.0), angle(min_angle_deg * kPi / 180.0, max_angle_deg * kPi / 180.0),
      dist(2.6, 3.6);
  const double a = angle(*rng), az = kPi * u(*rng), d = dist(*rng);
  const Eigen::Vector3d eye = d * Eigen::Vector3d(std::sin(a) * std::cos(az), std::sin(a) * std::sin(az), std::cos(a));
  const Eigen::Vector3d drift = 0.01 * Eigen::Vector3d(u(*rng), u(*rng), 0.3 * u(*rng)).normalized();
  const Eigen::Vector3d target(0.1 * u(*rng), 0.1 * u(*rng), 0.0);
  std::vector<Eigen::Isometry3d> out;
  for (int k = 0; k < frames; ++k)
  {
    out.push_back(lookAt(eye + k * drift, target, kUp));
  }
  return out;
}

/// The estimate is nearer the mirrored pose (the other planar solution of the exact corners of `tag`) than the truth.
bool flipped(const PoseEstimate& e, const TagMap& map, int tag, const Eigen::Isometry3d& T_world_cam,
             const CameraModel& camera)
{
  std::mt19937 none(0);
  const auto exact = observe(map, {tag}, T_world_cam, camera, 0.0, &none);
  if (exact.size() != 1 || !std::isfinite(exact[0].reprojection_error_alt))
  {
    return false;
  }
  const Eigen::Isometry3d truth = T_world_cam * invert(mount());
  const Eigen::Isometry3d mirror = vehiclePoseFromTag(map.tags.at(tag).T_world_tag, exact[0].T_cam_tag_alt, mount());
  return rotationDistance(e.T_world_base, mirror) < rotationDistance(e.T_world_base, truth);
}

TEST(FusedPose, FlipRejectedByASecondTagInTheSameFrame)
{
  // Tag 0 seen from about 3 m, 15-30 degrees off its normal, 1 px noise: the single-tag best solution is sometimes
  // the mirrored one. Another tag in view decides in that frame, fresh or after a history of single-tag frames
  // (whatever branch that history followed).
  const TagMap map = labMap();
  const CameraModel camera = labCamera();
  const double sigma = 1.0;
  std::mt19937 rng(9);
  int best_tag_flips = 0, fused_flips = 0, after_history_flips = 0, n = 0;
  for (int trial = 0; trial < 300; ++trial)
  {
    std::uniform_real_distribution<double> u(-1.0, 1.0), angle(15.0 * kPi / 180.0, 30.0 * kPi / 180.0), dist(2.5, 3.5);
    const double a = angle(rng), az = kPi * u(rng), d = dist(rng);
    const Eigen::Vector3d eye =
        d * Eigen::Vector3d(std::sin(a) * std::cos(az), std::sin(a) * std::sin(az), std::cos(a));
    const Eigen::Isometry3d T_world_cam = lookAt(eye, {0.45, 0.45, 0.0}, kUp);
    const auto single = observe(map, {0}, T_world_cam, camera, sigma, &rng);
    const auto pair = observe(map, {0, 4}, T_world_cam, camera, sigma, &rng);
    if (single.size() != 1 || pair.size() != 2)
    {
      continue;
    }
    ++n;
    Localiser lb(params(Estimator::kBestTag, sigma));
    const PoseEstimate eb = lb.estimate(single, map, camera, mount(), 0.0);
    ASSERT_TRUE(eb.valid);
    best_tag_flips += flipped(eb, map, 0, T_world_cam, camera);
    Localiser lf(params(Estimator::kFused, sigma));
    const PoseEstimate ef = lf.estimate(pair, map, camera, mount(), 0.0);
    ASSERT_TRUE(ef.valid);
    fused_flips += flipped(ef, map, 0, T_world_cam, camera);
    // Ten single-tag frames first (the tracks follow both branches, maybe preferring the wrong one), then the pair.
    Localiser lh(params(Estimator::kFused, sigma));
    for (int k = 0; k < 10; ++k)
    {
      ASSERT_TRUE(
          lh.estimate(observe(map, {0}, T_world_cam, camera, sigma, &rng), map, camera, mount(), 0.1 * k).valid);
    }
    const PoseEstimate eh = lh.estimate(pair, map, camera, mount(), 1.0);
    ASSERT_TRUE(eh.valid);
    after_history_flips += flipped(eh, map, 0, T_world_cam, camera);
    // the image's own pose is the same minimum (to the solver's tolerance) as without the history, and the motion
    // filter's, which the history fills in, stays inside that image's 99.9 % ellipsoid: the image decides
    EXPECT_LT(rotationDistance(eh.image_T_world_base, ef.T_world_base), 1e-3) << "the history changed a decided image";
    EXPECT_TRUE(eh.motion.has_value());
    EXPECT_LT(nees(poseError(eh.T_world_base, ef.T_world_base), ef.covariance), 22.5)
        << "the motion filter moved a decided image out of its own uncertainty";
  }
  ASSERT_GT(n, 200);
  std::cout << "ambiguous views: " << n << ", best_tag flips " << best_tag_flips << ", fused with a second tag "
            << fused_flips << ", after ten single-tag frames " << after_history_flips << std::endl;
  EXPECT_GT(best_tag_flips, 5) << "the scenario must be ambiguous for the test to mean something";
  EXPECT_EQ(fused_flips, 0);
  EXPECT_EQ(after_history_flips, 0);
}

TEST(FusedPose, SingleTagStreakFollowsBothBranchesAndCoversTheAlternative)
{
  // 40 seeded streaks of 30 frames of a far single tag (0.5 px noise): per image the planar solutions are close to a
  // tie and best_tag picks the mirrored one often. The fused estimator keeps both branches as tracks and
  // their accumulated evidence decides: it is on the wrong branch far less often, never for more than 10 frames in
  // a row, and while the branches cannot be told apart its covariance covers the alternative.
  const TagMap map = labMap();
  const CameraModel camera = labCamera();
  const double sigma = 0.5;
  std::mt19937 rng(21);
  int frames = 0, best_flips = 0, fused_flips = 0, longest = 0, flagged_flips = 0;
  double nees_sum = 0.0;
  for (int seed = 0; seed < 40; ++seed)
  {
    Localiser lf(params(Estimator::kFused, sigma)), lb(params(Estimator::kBestTag, sigma));
    int run = 0;
    const auto poses = farSingleTagStreak(&rng, 30);
    for (std::size_t k = 0; k < poses.size(); ++k)
    {
      const auto obs = observe(map, {0}, poses[k], camera, sigma, &rng);
      ASSERT_EQ(obs.size(), 1u);
      const PoseEstimate ef = lf.estimate(obs, map, camera, mount(), 0.1 * k);
      const PoseEstimate eb = lb.estimate(obs, map, camera, mount(), 0.1 * k);
      ASSERT_TRUE(ef.valid && eb.valid);
      ++frames;
      best_flips += flipped(eb, map, 0, poses[k], camera);
      const bool f = flipped(ef, map, 0, poses[k], camera);
      fused_flips += f;
      flagged_flips += f && ef.ambiguous;
      run = f ? run + 1 : 0;
      longest = std::max(longest, run);
      nees_sum += std::min(100.0, nees(poseError(poses[k] * invert(mount()), ef.T_world_base), ef.covariance));
    }
  }
  std::cout << "far single-tag streaks: " << frames << " frames, best_tag flips " << best_flips << ", fused flips "
            << fused_flips << " (" << flagged_flips << " flagged ambiguous), longest fused run " << longest
            << ", mean NEES (capped at 100) " << nees_sum / frames << std::endl;
  EXPECT_GT(best_flips, frames / 20) << "the scenario must be ambiguous for the test to mean something";
  EXPECT_LE(fused_flips, best_flips / 2);
  EXPECT_LE(longest, 10);
  // consistent (4-8) with the lone tag's covariance carried through the exact map (LocaliserParams::
  // lone_tag_sigma_points; linearised it is 10.9 here)
  EXPECT_GT(nees_sum / frames, 4.0);
  EXPECT_LT(nees_sum / frames, 8.0);
}

TEST(FusedPose, MotionFilterFillsInTheSwingOfAFarSingleTag)
{
  // 40 seeded streaks of 30 frames of a far single tag seen within 8 deg of its normal, drifting at 0.1 m/s (0.1 px
  // noise, the rendered scenes' corners; the refusing default): each image leaves the camera's swing about the tag
  // loose (the two planar solutions merge into one broad minimum); the motion filter takes it from the images before.
  // Against each image's pose alone, on the same corners, over the frames both publish after the first ten:
  // smaller errors, and a covariance no more overconfident than the images' own.
  const TagMap map = labMap();
  const CameraModel camera = labCamera();
  const double sigma = 0.1;
  std::mt19937 rng(31);
  double e_image = 0.0, e_filtered = 0.0, r_image = 0.0, r_filtered = 0.0, nees_filtered = 0.0, nees_image = 0.0;
  int n = 0, restarts = 0, updates = 0;
  for (int seed = 0; seed < 40; ++seed)
  {
    LocaliserParams on = params(Estimator::kFused, sigma), off = on;
    on.max_alternative_probability = off.max_alternative_probability = 0.01;
    off.motion_filter = false;
    Localiser lf(on), li(off);
    const auto poses = farSingleTagStreak(&rng, 30, 0.0, 8.0);
    for (std::size_t k = 0; k < poses.size(); ++k)
    {
      const auto obs = observe(map, {0}, poses[k], camera, sigma, &rng);
      const PoseEstimate ef = lf.estimate(obs, map, camera, mount(), 0.1 * k);
      const PoseEstimate ei = li.estimate(obs, map, camera, mount(), 0.1 * k);
      ASSERT_EQ(ef.valid, ei.valid) << "the filter must not change which images get a pose";
      if (!ef.valid)
      {
        continue;
      }
      // the image's own pose is the unfiltered estimator's
      EXPECT_LT(translationError(ef.image_T_world_base, ei.T_world_base), 1e-9);
      restarts += ef.motion == MotionUpdate::kRestarted;
      updates += ef.motion == MotionUpdate::kUpdated;
      if (k < 10)
      {
        continue;
      }
      const Eigen::Isometry3d truth = poses[k] * invert(mount());
      e_image += std::pow(translationError(ei.T_world_base, truth), 2);
      e_filtered += std::pow(translationError(ef.T_world_base, truth), 2);
      r_image += std::pow(rotationDistance(ei.T_world_base, truth), 2);
      r_filtered += std::pow(rotationDistance(ef.T_world_base, truth), 2);
      nees_filtered += std::min(100.0, nees(poseError(truth, ef.T_world_base), ef.covariance));
      nees_image += std::min(100.0, nees(poseError(truth, ei.T_world_base), ei.covariance));
      ++n;
    }
  }
  ASSERT_GT(n, 500);
  const double rms_i = std::sqrt(e_image / n), rms_f = std::sqrt(e_filtered / n);
  std::cout << "far single-tag streaks, frames 10-29 published: " << n << "; position RMS per image " << 1e3 * rms_i
            << " mm, filtered " << 1e3 * rms_f << " mm; rotation RMS " << std::sqrt(r_image / n) * 180.0 / kPi << " / "
            << std::sqrt(r_filtered / n) * 180.0 / kPi << " deg; mean NEES (capped at 100) per image " << nees_image / n
            << ", filtered " << nees_filtered / n << "; filter updates " << updates << ", restarts " << restarts
            << std::endl;
  // (measured: 0.79 and 0.79 of the per-image RMS; NEES 21.7 against the images' own 19.5: near face-on the
  // image's likelihood is flatter than its linearisation, which the filter inherits but must not worsen much)
  EXPECT_LT(rms_f, 0.85 * rms_i);
  EXPECT_LT(r_filtered, 0.85 * 0.85 * r_image);
  EXPECT_LT(nees_filtered, 1.3 * nees_image);
  EXPECT_GT(updates, 10 * restarts);
}

TEST(FusedPose, RefusingAmbiguousPosesPublishesOnlyTheSeparatedOnes)
{
  // The same kind of streaks, one localiser publishing every pose and one refusing those whose alternatives keep
  // more than 1 % (max_alternative_probability 0.01), fed the same corners: the second refuses exactly the frames the
  // first flags ambiguous, its likeliest pose is the same there (the tracks go on alike), and of what it publishes
  // only a few frames are on the mirrored branch.
  const TagMap map = labMap();
  const CameraModel camera = labCamera();
  const double sigma = 0.5;
  std::mt19937 rng(22);
  int frames = 0, ambiguous = 0, refused = 0, flips_published = 0, flips_all = 0;
  for (int seed = 0; seed < 20; ++seed)
  {
    LocaliserParams refusing = params(Estimator::kFused, sigma);
    refusing.max_alternative_probability = 0.01;
    Localiser lp(params(Estimator::kFused, sigma)), lr(refusing);
    const auto poses = farSingleTagStreak(&rng, 30);
    for (std::size_t k = 0; k < poses.size(); ++k)
    {
      const auto obs = observe(map, {0}, poses[k], camera, sigma, &rng);
      const PoseEstimate ep = lp.estimate(obs, map, camera, mount(), 0.1 * k);
      const PoseEstimate er = lr.estimate(obs, map, camera, mount(), 0.1 * k);
      ASSERT_TRUE(ep.valid);
      ++frames;
      ambiguous += ep.ambiguous;
      refused += er.refused_ambiguous;
      EXPECT_EQ(er.valid, !ep.ambiguous) << "streak " << seed << " frame " << k;
      EXPECT_EQ(er.refused_ambiguous, ep.ambiguous);
      // the likeliest pose of the image itself (the motion filters differ: the refusing one skips refused frames)
      EXPECT_LT((er.image_T_world_cam.translation() - ep.image_T_world_cam.translation()).norm(), 1e-9);
      if (er.refused_ambiguous)
      {
        EXPECT_NE(er.message.find("ambiguous"), std::string::npos) << er.message;
      }
      const bool f = flipped(ep, map, 0, poses[k], camera);
      flips_all += f;
      flips_published += f && er.valid;
    }
  }
  std::cout << "refusing ambiguous poses: " << frames << " frames, " << refused << " refused, mirrored branch in "
            << flips_all << " published by the other, " << flips_published << " published here" << std::endl;
  EXPECT_GT(ambiguous, frames / 20) << "the scenario must be ambiguous for the test to mean something";
  EXPECT_EQ(refused, ambiguous);
  EXPECT_LE(flips_published * 4, flips_all);
}

/// The attitude sensor for an image taken from T_world_cam: the world's down (-kUp) and the camera's, measured with
/// `tilt` (rad) of noise about each axis normal to it; with heading > 0 also the orientation with that noise about
/// down.
AttitudePrior noisyAttitude(const Eigen::Isometry3d& T_world_cam, double tilt, double heading, std::mt19937* rng)
{
  std::normal_distribution<double> n(0.0, 1.0);
  AttitudePrior g;
  g.down_world = -kUp;
  g.tilt_sigma = tilt;
  const Eigen::Vector3d d = T_world_cam.linear().transpose() * g.down_world;
  const Eigen::Vector3d a = d.unitOrthogonal(), b = d.cross(a);
  const Eigen::Matrix3d tilt_error(Eigen::AngleAxisd(tilt * n(*rng), a) * Eigen::AngleAxisd(tilt * n(*rng), b));
  g.down_cam = tilt_error * d;
  if (heading > 0.0)
  {
    g.has_heading = true;
    g.heading_sigma = heading;
    g.R_world_cam = Eigen::AngleAxisd(heading * n(*rng), g.down_world).toRotationMatrix() * T_world_cam.linear() *
                    tilt_error.transpose();
  }
  return g;
}

/// Rotation error of an estimate about the two world axes normal to down (the tilt), radians, and its variance by the
/// covariance (the sum over those two axes).
std::pair<double, double> tiltError(const PoseEstimate& e, const Eigen::Isometry3d& truth)
{
  const Vector6d err = poseError(truth, e.T_world_base);
  const Eigen::Vector3d g = -kUp;
  const Eigen::Vector3d rot = err.tail<3>();
  const Eigen::Matrix3d P = Eigen::Matrix3d::Identity() - g * g.transpose();
  return {(P * rot).norm(), (P * e.covariance.bottomRightCorner<3, 3>() * P).trace()};
}

TEST(FusedPose, AttitudePriorSeparatesTheBranchesOfAFarSingleTag)
{
  // The far single-tag streaks again, with the refusing default (max_alternative_probability 0.01): without a prior
  // many frames are ambiguous (refused) and some published on the mirrored branch. Gravity (0.2 deg) decides the
  // frames whose mirror differs in tilt; gravity and a heading (1 deg) decide every frame.
  const TagMap map = labMap();
  const CameraModel camera = labCamera();
  const double sigma = 0.5, tilt = 0.2 * kPi / 180.0, heading = 1.0 * kPi / 180.0;
  std::mt19937 rng(23);
  struct Count
  {
    int published = 0, flips = 0, far_off = 0, far_off_with_prior = 0, used = 0, rejected = 0;
    double err_sq = 0.0, nees = 0.0, tilt_sq = 0.0, tilt_var = 0.0;
  } plain_c, gravity_c, full_c;
  int frames = 0;
  for (int seed = 0; seed < 40; ++seed)
  {
    LocaliserParams p = params(Estimator::kFused, sigma);
    p.max_alternative_probability = 0.01;
    Localiser plain(p), gravity(p), full(p);
    const auto poses = farSingleTagStreak(&rng, 30);
    for (std::size_t k = 0; k < poses.size(); ++k)
    {
      const auto obs = observe(map, {0}, poses[k], camera, sigma, &rng);
      ASSERT_EQ(obs.size(), 1u);
      const AttitudePrior ag = noisyAttitude(poses[k], tilt, 0.0, &rng);
      const AttitudePrior af = noisyAttitude(poses[k], tilt, heading, &rng);
      const Eigen::Isometry3d truth = poses[k] * invert(mount());
      ++frames;
      const std::pair<Localiser*, const AttitudePrior*> runs[3] = {{&plain, nullptr}, {&gravity, &ag}, {&full, &af}};
      Count* counts[3] = {&plain_c, &gravity_c, &full_c};
      for (int m = 0; m < 3; ++m)
      {
        const PoseEstimate e = runs[m].first->estimate(obs, map, camera, mount(), 0.1 * k, runs[m].second);
        Count& c = *counts[m];
        c.used += e.attitude_used;
        c.rejected += e.attitude_rejected;
        EXPECT_EQ(e.heading_used, m == 2 && e.attitude_used);
        if (!e.valid)
        {
          continue;
        }
        ++c.published;
        c.flips += flipped(e, map, 0, poses[k], camera);
        const bool far_off = rotationDistance(e.T_world_base, truth) > 5.0 * kPi / 180.0;
        c.far_off += far_off;
        c.far_off_with_prior += far_off && e.attitude_used;
        c.err_sq += std::pow(translationError(e.T_world_base, truth), 2);
        c.nees += std::min(100.0, nees(poseError(truth, e.T_world_base), e.covariance));
        if (m == 0 || e.attitude_used)
        {
          const auto [t, var] = tiltError(e, truth);
          c.tilt_sq += t * t;
          c.tilt_var += var;
        }
      }
    }
  }
  for (const auto& [name, c] : {std::pair<const char*, const Count*>{"no prior", &plain_c},
                                {"gravity", &gravity_c},
                                {"gravity and heading", &full_c}})
  {
    std::cout << "far single-tag streaks, " << name << ": " << frames << " frames, published " << c->published
              << ", mirrored " << c->flips << ", rotation error > 5 deg " << c->far_off << " (with the prior "
              << c->far_off_with_prior << "), prior used " << c->used << " rejected " << c->rejected
              << ", RMS position " << 1e3 * std::sqrt(c->err_sq / c->published) << " mm, tilt RMS "
              << std::sqrt(c->tilt_sq / c->published) * 180.0 / kPi << " deg (covariance "
              << std::sqrt(c->tilt_var / c->published) * 180.0 / kPi << "), mean NEES " << c->nees / c->published
              << std::endl;
  }
  EXPECT_LT(plain_c.published, frames * 19 / 20) << "the scenario must be ambiguous for the test to mean something";
  EXPECT_GT(plain_c.flips, 0);
  EXPECT_EQ(plain_c.used + plain_c.rejected, 0);
  // without the prior the lone tag's covariance holds (4-8; linearised instead of through the exact map it is 13.3)
  EXPECT_GT(plain_c.nees / plain_c.published, 4.0);
  EXPECT_LT(plain_c.nees / plain_c.published, 8.0);
  // gravity alone: more published, fewer mirrored
  EXPECT_GT(gravity_c.published, plain_c.published);
  EXPECT_LE(gravity_c.flips, plain_c.flips);
  // gravity and heading: every frame, none mirrored, the tilt as the covariance says (RMS within a factor 1.5)
  EXPECT_GE(full_c.used, frames * 99 / 100);
  EXPECT_GE(full_c.published, frames * 99 / 100);
  // (near the tag's normal the mirror is within a degree of the truth: "mirrored" is then noise, the error small;
  // a frame whose corners contradict the prior beyond attitude_gate_chi2 gets no pose)
  EXPECT_EQ(full_c.far_off_with_prior, 0);
  EXPECT_EQ(full_c.far_off, 0) << "a frame whose prior was left out is refused (refuse_attitude_conflict)";
  EXPECT_LE(full_c.flips, plain_c.flips / 2);
  EXPECT_LT(full_c.err_sq / full_c.published, plain_c.err_sq / plain_c.published);
  EXPECT_LT(full_c.tilt_sq, 2.25 * full_c.tilt_var);
  EXPECT_GT(full_c.tilt_sq, full_c.tilt_var / 2.25);
  EXPECT_GT(full_c.nees / full_c.published, 3.0);
  EXPECT_LT(full_c.nees / full_c.published, 9.0);
}

TEST(FusedPose, AttitudePriorThatContradictsTheTagsIsGatedNotAbsorbed)
{
  // Three tags in view fix the rotation to about 0.3 deg: a prior 5 deg off disagrees with the candidate the image
  // decides and is left out: no pose by default (refuse_attitude_conflict), the pose without it otherwise; a right
  // prior of 0.2 deg makes the rotation better.
  const TagMap map = labMap();
  const CameraModel camera = labCamera();
  std::mt19937 rng(41);
  int trials = 0;
  double rot_plain = 0.0, rot_aided = 0.0;
  for (int trial = 0; trial < 30; ++trial)
  {
    const Eigen::Isometry3d T_world_cam = randomView(&rng, {0.8, 0.1, 0.0}, 1.2, 2.0);
    const auto obs = observe(map, {0, 1, 2}, T_world_cam, camera, 0.3, &rng);
    if (obs.size() != 3)
    {
      continue;
    }
    ++trials;
    LocaliserParams publishing = params(Estimator::kFused, 0.3);
    publishing.refuse_attitude_conflict = false;
    Localiser plain(params(Estimator::kFused, 0.3)), wrong(publishing), right(params(Estimator::kFused, 0.3)),
        refusing(params(Estimator::kFused, 0.3));
    const PoseEstimate ep = plain.estimate(obs, map, camera, mount(), 0.0);
    AttitudePrior bad = noisyAttitude(T_world_cam, 0.0035, 0.0, &rng);
    bad.down_cam = Eigen::AngleAxisd(5.0 * kPi / 180.0, bad.down_cam.unitOrthogonal()) * bad.down_cam;
    const PoseEstimate ew = wrong.estimate(obs, map, camera, mount(), 0.0, &bad);
    const PoseEstimate eref = refusing.estimate(obs, map, camera, mount(), 0.0, &bad);
    EXPECT_FALSE(eref.valid);
    EXPECT_TRUE(eref.refused_attitude && eref.attitude_rejected) << eref.message;
    EXPECT_NE(eref.message.find("IMU"), std::string::npos) << eref.message;
    const AttitudePrior good = noisyAttitude(T_world_cam, 0.0035, 0.0, &rng);
    const PoseEstimate er = right.estimate(obs, map, camera, mount(), 0.0, &good);
    ASSERT_TRUE(ep.valid && ew.valid && er.valid);
    EXPECT_TRUE(ew.attitude_rejected);
    EXPECT_FALSE(ew.attitude_used);
    EXPECT_EQ(ew.attitude_chi2, -1.0);
    EXPECT_LT(translationError(ew.T_world_base, ep.T_world_base), 1e-9);
    EXPECT_TRUE(er.attitude_used);
    EXPECT_FALSE(er.attitude_rejected);
    EXPECT_GE(er.attitude_chi2, 0.0);
    const Eigen::Isometry3d truth = T_world_cam * invert(mount());
    rot_plain += rotationDistance(ep.T_world_base, truth);
    rot_aided += rotationDistance(er.T_world_base, truth);
  }
  EXPECT_GT(trials, 15);
  // the tags leave the tilt to about 0.3 deg here: a right prior of 0.2 deg makes the rotation better
  EXPECT_LT(rot_aided, 0.8 * rot_plain);
}

/// Views of a near tag (1.5-2 m, 15-30 deg off its normal) beside a far grazing one (2.7-3.6 m, 55-70 deg), seeded:
/// refined corners whose noise is what the corner-noise model says for each (the far tag's larger than the near
/// one's: an edge-fit part of 0.02 px on an 80 px tag, its variance growing as 1 / size, plus the model's isotropic
/// terms), the far tag's times `far_noise` (1 = the model is right).
struct GrazingView
{
  std::vector<TagObservation> obs;
  Eigen::Isometry3d truth;  ///< T_world_base
};
TagMap grazingMap()
{
  TagMap map;
  MapTag near_tag, far_tag;
  near_tag.id = 0;
  near_tag.size = far_tag.size = kSize;
  far_tag.id = 1;
  far_tag.T_world_tag.translation() = Eigen::Vector3d(2.8, 0.3, 0.0);  // the same wall, far to the side
  map.tags[0] = near_tag;
  map.tags[1] = far_tag;
  return map;
}
std::vector<GrazingView> grazingBesideNear(unsigned seed, double far_noise, int count)
{
  const TagMap map = grazingMap();
  const CameraModel camera = labCamera();
  const CornerNoiseModel model;
  std::mt19937 rng(seed);
  std::normal_distribution<double> n01(0.0, 1.0);
  std::vector<GrazingView> views;
  for (int trial = 0; trial < 20 * count && static_cast<int>(views.size()) < count; ++trial)
  {
    std::uniform_real_distribution<double> u(-1.0, 1.0), angle(15.0 * kPi / 180.0, 30.0 * kPi / 180.0), dist(1.5, 2.0);
    const double a = angle(rng), az = kPi * u(rng), d = dist(rng);
    const Eigen::Vector3d eye =
        d * Eigen::Vector3d(std::sin(a) * std::cos(az), std::sin(a) * std::sin(az), std::cos(a));
    const Eigen::Isometry3d T_world_cam = lookAt(eye, 0.6 * map.tags.at(1).T_world_tag.translation(), kUp);
    std::mt19937 none(0);
    auto obs = observe(map, {0, 1}, T_world_cam, camera, 0.0, &none);
    if (obs.size() != 2)
    {
      continue;
    }
    const double far_angle = obs[1].viewing_angle * 180.0 / kPi, far_dist = obs[1].distance;
    if (far_angle < 55.0 || far_angle > 70.0 || far_dist < 2.7 || far_dist > 3.6)
    {
      continue;
    }
    for (TagObservation& o : obs)
    {
      o.detection.refined = true;
      const double size_px = quadSizePx(o.detection.corners);
      o.detection.fit_covariance.fill(0.02 * 0.02 * (80.0 / size_px) * Eigen::Matrix2d::Identity());
      const auto cov = model.cornerCovariances(o.detection, &o);
      const double factor = o.detection.id == 1 ? far_noise : 1.0;
      for (int k = 0; k < 4; ++k)
      {
        const Eigen::Matrix2d L = cov[k].llt().matrixL();
        o.detection.corners[k] += factor * (L * Eigen::Vector2d(n01(rng), n01(rng)));
      }
      const Detection det = o.detection;
      o = *estimateTagPose(det, kSize, camera);
    }
    views.push_back({obs, T_world_cam * invert(mount())});
  }
  return views;
}

double largestPositionSigma(const PoseEstimate& e)
{
  return largestSigma(e.covariance.topLeftCorner<3, 3>());
}

TEST(FusedPose, GrazingFarTagDoesNotSpoilANearOne)
{
  // With each corner weighted by its model covariance the fused pose is on average better than the near tag alone
  // (Eq. 6 picks it), never more than 3 sigma worse, and better than the same corners weighted equally. The model
  // is right here, so tag_noise_test scales few tags (a 1 % test) and costs nothing on average.
  const TagMap map = grazingMap();
  const CameraModel camera = labCamera();
  const CornerNoiseModel model;
  double sum_fused = 0.0, sum_best = 0.0, sum_equal = 0.0, sum_unscaled = 0.0;
  int n = 0, worse3 = 0, scaled = 0;
  for (const GrazingView& v : grazingBesideNear(41, 1.0, 150))
  {
    ++n;
    LocaliserParams pf;  // the model
    LocaliserParams pu;  // the model, no tag_noise_test
    pu.tag_noise_test = 0.0;
    LocaliserParams pe;  // one sigma for every corner: the near tag's
    pe.corner_sigma_px = std::sqrt(model.cornerCovariances(v.obs[0].detection, &v.obs[0])[0](0, 0));
    LocaliserParams pb;
    pb.estimator = Estimator::kBestTag;
    const PoseEstimate ef = Localiser(pf).estimate(v.obs, map, camera, mount(), 0.0);
    const PoseEstimate eu = Localiser(pu).estimate(v.obs, map, camera, mount(), 0.0);
    const PoseEstimate ee = Localiser(pe).estimate(v.obs, map, camera, mount(), 0.0);
    const PoseEstimate eb = Localiser(pb).estimate(v.obs, map, camera, mount(), 0.0);
    ASSERT_TRUE(ef.valid && eu.valid && ee.valid && eb.valid);
    EXPECT_EQ(eb.tags[0].status, TagStatus::kUsed) << "Eq. 6 takes the near tag";
    const double e_f = translationError(ef.T_world_base, v.truth), e_b = translationError(eb.T_world_base, v.truth);
    sum_fused += e_f;
    sum_best += e_b;
    sum_equal += translationError(ee.T_world_base, v.truth);
    sum_unscaled += translationError(eu.T_world_base, v.truth);
    worse3 += e_f - e_b > 3.0 * largestPositionSigma(ef);
    scaled += (ef.tags[0].noise_scale > 1.0) + (ef.tags[1].noise_scale > 1.0);
  }
  ASSERT_GT(n, 100);
  std::cout << "grazing beside near: " << n << " views, mean error fused " << 1e3 * sum_fused / n
            << " mm (without tag_noise_test " << 1e3 * sum_unscaled / n << "), near tag alone " << 1e3 * sum_best / n
            << " mm, equal weights " << 1e3 * sum_equal / n << " mm; fused > 3 sigma worse " << worse3
            << "; tags scaled " << scaled << " of " << 2 * n << std::endl;
  EXPECT_LE(sum_fused, sum_best);
  EXPECT_LT(sum_fused, sum_equal);
  EXPECT_LE(sum_fused, 1.02 * sum_unscaled);
  EXPECT_LE(scaled, 2 * n / 25);  // a 1 % test on each of 2 tags: a few percent at most
  EXPECT_EQ(worse3, 0);
}

TEST(FusedPose, FarTagNoisierThanItsModelIsScaledNotBelieved)
{
  // The same views with the far grazing tag's corners 4 times noisier than its model says (a smear or bias that the
  // model under-predicts, as in the fast moves of the rendered episodes). Without tag_noise_test the far tag pulls
  // the pose and the covariance believes it; with it the far tag's noise is scaled from its residual: the error is
  // lower on average, the covariance covers it (mean NEES of the 6-dof pose near 6, not far above) and fewer
  // frames are more than 3 sigma worse than the near tag alone.
  const TagMap map = grazingMap();
  const CameraModel camera = labCamera();
  double sum_scaled = 0.0, sum_unscaled = 0.0, sum_best = 0.0, nees_scaled = 0.0, nees_unscaled = 0.0;
  int n = 0, worse3_scaled = 0, worse3_unscaled = 0, far_scaled = 0, near_scaled = 0;
  for (const GrazingView& v : grazingBesideNear(43, 4.0, 150))
  {
    ++n;
    LocaliserParams ps;
    LocaliserParams pu;
    pu.tag_noise_test = 0.0;
    LocaliserParams pb;
    pb.estimator = Estimator::kBestTag;
    const PoseEstimate es = Localiser(ps).estimate(v.obs, map, camera, mount(), 0.0);
    const PoseEstimate eu = Localiser(pu).estimate(v.obs, map, camera, mount(), 0.0);
    const PoseEstimate eb = Localiser(pb).estimate(v.obs, map, camera, mount(), 0.0);
    ASSERT_TRUE(es.valid && eu.valid && eb.valid);
    const double e_s = translationError(es.T_world_base, v.truth), e_u = translationError(eu.T_world_base, v.truth);
    const double e_b = translationError(eb.T_world_base, v.truth);
    sum_scaled += e_s;
    sum_unscaled += e_u;
    sum_best += e_b;
    nees_scaled += nees(poseError(v.truth, es.T_world_base), es.covariance);
    nees_unscaled += nees(poseError(v.truth, eu.T_world_base), eu.covariance);
    worse3_scaled += e_s - e_b > 3.0 * largestPositionSigma(es);
    worse3_unscaled += e_u - e_b > 3.0 * largestPositionSigma(eu);
    far_scaled += es.tags[1].noise_scale > 1.0;
    near_scaled += es.tags[0].noise_scale > 1.0;
  }
  ASSERT_GT(n, 100);
  std::cout << "far tag 4x noisier than its model: " << n << " views, mean error " << 1e3 * sum_scaled / n
            << " mm with tag_noise_test, " << 1e3 * sum_unscaled / n << " mm without, near tag alone "
            << 1e3 * sum_best / n << " mm; mean NEES " << nees_scaled / n << " / " << nees_unscaled / n
            << "; > 3 sigma worse than the near tag " << worse3_scaled << " / " << worse3_unscaled
            << "; far tag scaled in " << far_scaled << ", near tag in " << near_scaled << std::endl;
  EXPECT_LT(sum_scaled, 0.9 * sum_unscaled);
  EXPECT_LT(nees_scaled / n, 8.0);
  EXPECT_LT(nees_scaled, 0.5 * nees_unscaled);
  EXPECT_LT(worse3_scaled, worse3_unscaled);
  EXPECT_GT(far_scaled, n / 2);
  EXPECT_LE(near_scaled, n / 25);  // the near tag agrees with its model: a 1 % test, a few percent at most
}

TEST(FusedPose, TrackHistoryNeverOverridesADecisiveImage)
{
  // A fused localiser that has followed a camera 1 m to the side for a second gets an image whose tags decide: the
  // result is the image's own best pose (the same as a fresh localiser's), not the tracked one.
  const TagMap map = labMap();
  const CameraModel camera = labCamera();
  std::mt19937 rng(31);
  const Eigen::Isometry3d T_a = lookAt({0.2, 0.1, 2.0}, {0.3, 0.0, 0.0}, kUp);
  const Eigen::Isometry3d T_b = lookAt({0.3, 0.1, 2.05}, {0.35, 0.0, 0.0}, kUp);  // 10 cm away: within the gate
  Localiser loc(params(Estimator::kFused, 0.1));
  for (int k = 0; k < 10; ++k)
  {
    ASSERT_TRUE(loc.estimate(observe(map, {0, 1, 2}, T_a, camera, 0.1, &rng), map, camera, mount(), 0.1 * k).valid);
  }
  const auto obs_b = observe(map, {0, 1, 2}, T_b, camera, 0.1, &rng);
  Localiser fresh(params(Estimator::kFused, 0.1));
  const PoseEstimate ref = fresh.estimate(obs_b, map, camera, mount(), 1.0);
  const PoseEstimate est = loc.estimate(obs_b, map, camera, mount(), 1.0);
  ASSERT_TRUE(est.valid && ref.valid);
  EXPECT_LT(translationError(est.T_world_base, ref.T_world_base), 1e-6);
  EXPECT_FALSE(est.ambiguous);
  EXPECT_EQ(est.candidates, 1);
}

TEST(FusedPose, MovedTagIsDroppedAndReported)
{
  const TagMap map = labMap();
  const CameraModel camera = labCamera();
  std::mt19937 rng(10);
  for (const bool rotate : {false, true})
  {
    // The world has tag 2 moved (10 cm, or turned 10 degrees about its normal) since the map was made.
    TagMap world = map;
    if (rotate)
    {
      world.tags[2].T_world_tag.linear() =
          world.tags[2].T_world_tag.linear() *
          Eigen::AngleAxisd(10.0 * kPi / 180.0, Eigen::Vector3d::UnitZ()).toRotationMatrix();
    }
    else
    {
      world.tags[2].T_world_tag.translation() += Eigen::Vector3d(0.1, 0.0, 0.0);
    }
    int reported = 0, n = 0;
    for (int trial = 0; trial < 50; ++trial)
    {
      const Eigen::Isometry3d T_world_cam = randomView(&rng, {0.6, 0.1, 0.0}, 1.5, 2.5);
      const Eigen::Isometry3d truth = T_world_cam * invert(mount());
      const auto obs = observe(world, {0, 1, 2, 3}, T_world_cam, camera, 0.3, &rng);
      if (obs.size() != 4)
      {
        continue;
      }
      ++n;
      Localiser loc(params(Estimator::kFused, 0.3));
      const PoseEstimate est = loc.estimate(obs, map, camera, mount(), 0.0);
      ASSERT_TRUE(est.valid);
      for (std::size_t i = 0; i < obs.size(); ++i)
      {
        if (obs[i].detection.id == 2)
        {
          reported += est.tags[i].status == TagStatus::kOutlier;
          if (est.tags[i].status == TagStatus::kOutlier)
          {
            EXPECT_NE(est.tags[i].reason.find("moved"), std::string::npos);
          }
        }
        else
        {
          EXPECT_EQ(est.tags[i].status, TagStatus::kUsed);
        }
      }
      EXPECT_EQ(est.num_used, 3);
      // As good as the covariance of the three good tags says (4 sigma).
      EXPECT_LT(nees(poseError(truth, est.T_world_base), est.covariance), 16.0 * 6.0);
    }
    ASSERT_GT(n, 20);
    EXPECT_EQ(reported, n) << (rotate ? "rotated" : "moved");
  }
}

TEST(FusedPose, StalePriorIsIgnored)
{
  // A wrong prior (1 m off) only counts while it is fresh; older than prior_max_age it is ignored, and a stamp going
  // backwards clears it.
  const TagMap map = labMap();
  const CameraModel camera = labCamera();
  std::mt19937 rng(11);
  const Eigen::Isometry3d T_a = lookAt({0.2, 0.1, 2.0}, {0.3, 0.0, 0.0}, kUp);
  const Eigen::Isometry3d T_b = lookAt({1.2, 0.3, 1.7}, {0.6, 0.0, 0.0}, kUp);
  Localiser loc(params(Estimator::kFused));
  ASSERT_TRUE(loc.estimate(observe(map, {0, 1, 2}, T_a, camera, 0.0, &rng), map, camera, mount(), 5.0).valid);
  Eigen::Isometry3d T_prev;
  double t_prev = 0.0;
  ASSERT_TRUE(loc.previousPose(&T_prev, &t_prev));
  EXPECT_EQ(t_prev, 5.0);
  EXPECT_LT(translationError(T_prev, T_a), 1e-6);
  const auto obs_b = observe(map, {0, 1, 2}, T_b, camera, 0.3, &rng);
  for (const double stamp : {7.0, 4.0})
  {
    Localiser fresh(params(Estimator::kFused));
    const PoseEstimate ref = fresh.estimate(obs_b, map, camera, mount(), stamp);
    const PoseEstimate est = loc.estimate(obs_b, map, camera, mount(), stamp);
    ASSERT_TRUE(est.valid && ref.valid);
    EXPECT_LT(translationError(est.T_world_base, ref.T_world_base), 1e-9);
  }
  loc.reset();
  EXPECT_FALSE(loc.previousPose(&T_prev, &t_prev));
}

}  // namespace
}  // namespace tagloc

int main(int argc, char** argv)
{
  testing::InitGoogleTest(&argc, argv);
  return RUN_ALL_TESTS();
}
