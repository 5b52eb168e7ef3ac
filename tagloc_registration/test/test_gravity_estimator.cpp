// gtests of the gravity (and depth) estimator and of the registrar's map carrying it: seeded synthetic tag poses,
// IMU gravity with white noise and a constant bias, pressure depths with noise.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <random>

#include "synthetic.h"
#include "tagloc_registration/gravity_estimator.h"
#include "tagloc_registration/registrar.h"

namespace tagloc
{
namespace
{
constexpr double kDeg = M_PI / 180.0;

/// A small rotation with independent N(0, sigma) components of its rotation vector.
Eigen::Matrix3d randomRotation(double sigma, std::mt19937& rng)
{
  std::normal_distribution<double> n(0.0, sigma);
  const Eigen::Vector3d w(n(rng), n(rng), n(rng));
  return w.norm() > 0.0 ? Eigen::AngleAxisd(w.norm(), w.normalized()).toRotationMatrix() : Eigen::Matrix3d::Identity();
}

/// Eight tags on the faces of a 2 m cage (two per vertical face), the world frame tilted against gravity.
struct Cage
{
  std::map<int, Eigen::Isometry3d> T_true_tag;  ///< in a gravity-aligned frame (z up)
  Eigen::Isometry3d T_true_world;               ///< the world frame (reference tag 0) in that frame

  Cage()
  {
    int id = 0;
    for (int face = 0; face < 4; ++face)
    {
      const double a = face * M_PI / 2.0;
      const Eigen::Vector3d out(std::cos(a), std::sin(a), 0.0);
      for (double h : {-0.4, 0.5})
      {
        const Eigen::Vector3d along(-std::sin(a), std::cos(a), 0.0);
        Eigen::Isometry3d T = test::tagFacing(out + 0.3 * h * along + Eigen::Vector3d(0, 0, h), -out);
        // Each tag a little tilted (tags are never mounted plumb).
        T.linear() = T.linear() * Eigen::AngleAxisd(0.05 * (id + 1), Eigen::Vector3d::UnitX()).toRotationMatrix();
        T_true_tag[id++] = T;
      }
    }
    T_true_world = T_true_tag[0];
  }

  /// Truth of down in the world frame.
  Eigen::Vector3d down() const
  {
    return T_true_world.linear().transpose() * -Eigen::Vector3d::UnitZ();
  }
  std::map<int, Eigen::Isometry3d> worldPoses() const
  {
    std::map<int, Eigen::Isometry3d> out;
    for (const auto& [id, T] : T_true_tag)
    {
      out[id] = T_true_world.inverse() * T;
    }
    return out;
  }
};

struct Noise
{
  double imu = 0.1 * kDeg;   ///< white attitude noise per axis
  double bias = 0.1 * kDeg;  ///< constant attitude bias per axis (drawn once per run)
  double tag = 0.05 * kDeg;  ///< single-image tag rotation noise per axis
  double depth = 0.01;       ///< metres, pressure noise
  double outliers = 0.0;     ///< fraction of images with a 10 deg gravity error
  bool depths = true;
};

constexpr double kReferenceDepth = 4.2;

/// Records of 300 frames at 30 Hz from a camera moving inside the cage, two tags per frame.
GravityEstimator makeRecords(const Cage& cage, const Noise& noise, std::mt19937& rng, unsigned* outliers = nullptr)
{
  GravityEstimatorParams params;
  params.bias_sigma = noise.bias;
  params.correlation_time = 1.0;
  GravityEstimator est(params);
  std::uniform_real_distribution<double> u(-0.3, 0.3);
  std::uniform_real_distribution<double> unit(0.0, 1.0);
  std::normal_distribution<double> dn(0.0, noise.depth);
  const Eigen::Matrix3d bias = randomRotation(noise.bias, rng);
  for (int k = 0; k < 300; ++k)
  {
    const int face = (k / 75) % 4;
    const double a = face * M_PI / 2.0;
    const Eigen::Vector3d out(std::cos(a), std::sin(a), 0.0);
    const Eigen::Vector3d eye = -0.2 * out + Eigen::Vector3d(u(rng), u(rng), u(rng));
    const Eigen::Isometry3d T_true_cam = lookAt(eye, out + Eigen::Vector3d(u(rng), u(rng), u(rng)));
    // The bias tilts the AHRS's gravity-aligned frame (constant in the world, does not average out as the vehicle
    // turns); the white noise is in the IMU's frame.
    const Eigen::Vector3d down_true_cam = T_true_cam.linear().transpose() * bias * -Eigen::Vector3d::UnitZ();
    GravityMeasurement g;
    Eigen::Matrix3d err = randomRotation(noise.imu, rng);
    if (unit(rng) < noise.outliers)
    {
      err = Eigen::AngleAxisd(10.0 * kDeg, Eigen::Vector3d(u(rng), u(rng), 1.0).normalized()).toRotationMatrix();
      if (outliers)
      {
        ++*outliers;
      }
    }
    g.down = err * down_true_cam;
    g.sigma = noise.imu;
    const double depth_cam =
        kReferenceDepth + (-Eigen::Vector3d::UnitZ()).dot(T_true_cam.translation() - cage.T_true_world.translation());
    for (int id : {2 * face, 2 * face + 1})
    {
      GravityRecord r;
      r.stamp = 100.0 + k / 30.0;
      r.tag = id;
      r.T_cam_tag = T_true_cam.inverse() * cage.T_true_tag.at(id);
      r.T_cam_tag.linear() = r.T_cam_tag.linear() * randomRotation(noise.tag, rng);
      r.rotation_covariance = noise.tag * noise.tag * Eigen::Matrix3d::Identity();
      r.aiding.gravity = g;
      if (noise.depths)
      {
        r.aiding.depth = depth_cam + dn(rng);
        r.aiding.depth_sigma = noise.depth;
      }
      std::string why;
      EXPECT_TRUE(est.add(r, &why)) << why;
    }
  }
  return est;
}

double angle(const Eigen::Vector3d& a, const Eigen::Vector3d& b)
{
  return std::atan2(a.cross(b).norm(), a.dot(b));
}

TEST(GravityEstimator, CageOf300FramesRecoversGravityWithinItsSigma)
{
  const Cage cage;
  const Noise noise;
  double nees = 0.0, depth_nees = 0.0;
  const int runs = 30;
  for (int seed = 0; seed < runs; ++seed)
  {
    std::mt19937 rng(7000 + seed);
    const GravityEstimator est = makeRecords(cage, noise, rng);
    const GravityEstimate g = est.estimate(cage.worldPoses());
    ASSERT_TRUE(g.ok) << g.error;
    EXPECT_EQ(g.records, 600u);
    EXPECT_EQ(g.frames, 300u);
    EXPECT_EQ(g.independent, 10u);  // 10 s of images, 1 s correlation time
    EXPECT_NEAR(g.down.norm(), 1.0, 1e-12);
    const double err = angle(g.down, cage.down());
    // The bias (0.1 deg per axis) dominates; white noise averages to ~0.01 deg over 10 independent seconds.
    EXPECT_LT(err, 4.0 * g.sigma) << seed;
    EXPECT_LT(err, 0.5 * kDeg) << seed;
    EXPECT_GE(g.sigma, noise.bias);
    EXPECT_LT(g.sigma, 1.5 * noise.bias);
    nees += err * err / (g.sigma * g.sigma);
    ASSERT_TRUE(g.has_depth);
    EXPECT_EQ(g.depth_records, 600u);
    const double derr = g.depth - kReferenceDepth;
    EXPECT_LT(std::abs(derr), 4.0 * g.depth_sigma) << seed;
    EXPECT_LT(std::abs(derr), 0.02) << seed;
    depth_nees += derr * derr / (g.depth_sigma * g.depth_sigma);
  }
  // err^2 / sigma^2 has 2 degrees of freedom (sigma is the larger axis, so a little less): its mean is in [1, 2.5]
  // for a consistent sigma; an overconfident sigma (no bias term) gives ~100, a sigma 3x too large 0.2.
  nees /= runs;
  depth_nees /= runs;
  std::printf("gravity over %d runs: mean err^2/sigma^2 %.3f; depth: mean err^2/sigma^2 %.3f\n", runs, nees,
              depth_nees);
  EXPECT_GT(nees, 0.6);
  EXPECT_LT(nees, 3.0);
  // The depth's sigma is dominated by the gravity's lever (the cage's 1 m) and the correlated pressure noise.
  EXPECT_LT(depth_nees, 3.0);
}

TEST(GravityEstimator, WithoutTheBiasTermTheSigmaWouldBeOverconfident)
{
  // The same records: sigma without the bias term (white part only) is far below the actual error.
  const Cage cage;
  Noise noise;
  noise.bias = 0.2 * kDeg;
  double err2 = 0.0, white2 = 0.0;
  for (int seed = 0; seed < 20; ++seed)
  {
    std::mt19937 rng(8000 + seed);
    const GravityEstimate g = makeRecords(cage, noise, rng).estimate(cage.worldPoses());
    ASSERT_TRUE(g.ok);
    err2 += std::pow(angle(g.down, cage.down()), 2);
    white2 += g.white_sigma * g.white_sigma;
  }
  EXPECT_GT(err2 / white2, 20.0);
}

TEST(GravityEstimator, OutliersAreGatedOut)
{
  const Cage cage;
  Noise noise;
  noise.outliers = 0.05;
  std::mt19937 rng(31);
  unsigned outliers = 0;
  const GravityEstimate g = makeRecords(cage, noise, rng, &outliers).estimate(cage.worldPoses());
  ASSERT_TRUE(g.ok) << g.error;
  ASSERT_GT(outliers, 5u);
  EXPECT_EQ(g.rejected, 2 * outliers);  // both tags' records of each such image
  EXPECT_LT(angle(g.down, cage.down()), 4.0 * g.sigma);
}

TEST(GravityEstimator, TheMapsUncertaintyIsPropagated)
{
  const Cage cage;
  Noise noise;
  noise.bias = 0.0;
  std::mt19937 rng(5);
  const GravityEstimator est = makeRecords(cage, noise, rng);
  const GravityEstimate exact = est.estimate(cage.worldPoses());
  std::map<int, Eigen::Matrix3d> cov;
  for (int id = 1; id < 8; ++id)
  {
    cov[id] = std::pow(0.5 * kDeg, 2) * Eigen::Matrix3d::Identity();
  }
  const GravityEstimate uncertain = est.estimate(cage.worldPoses(), cov);
  ASSERT_TRUE(exact.ok && uncertain.ok);
  EXPECT_NEAR(exact.map_sigma, 0.0, 1e-15);
  // Seven of eight tags at 0.5 deg, every face seen a quarter of the time: about 0.5 deg / sqrt(4 * ...) > 0.1 deg.
  EXPECT_GT(uncertain.map_sigma, 0.1 * kDeg);
  EXPECT_LT(uncertain.map_sigma, 0.5 * kDeg);
  EXPECT_GT(uncertain.sigma, exact.sigma);
}

TEST(GravityEstimator, WithoutRecordsThereIsNoGravity)
{
  const Cage cage;
  GravityEstimator est;
  GravityEstimate g = est.estimate(cage.worldPoses());
  EXPECT_FALSE(g.ok);
  EXPECT_EQ(g.error, "no gravity measurements");
  // Records of tags that are not in the map do not count either.
  std::mt19937 rng(3);
  const GravityEstimator some = makeRecords(cage, Noise(), rng);
  g = some.estimate({{42, Eigen::Isometry3d::Identity()}});
  EXPECT_FALSE(g.ok);
  EXPECT_EQ(g.error, "no gravity measurement of a tag in the map");
}

TEST(GravityEstimator, WrongLookingMeasurementsAreRefused)
{
  GravityEstimator est;
  GravityRecord good;
  good.tag = 0;
  good.aiding.gravity = GravityMeasurement{Eigen::Vector3d(0, 1, 0), 0.003};
  ASSERT_TRUE(est.add(good));
  const auto with = [&](auto edit)
  {
    GravityRecord r = good;
    edit(r);
    return r;
  };
  const std::vector<std::pair<GravityRecord, std::string>> bad = {
      {with([](GravityRecord& r) { r.aiding.gravity.reset(); }), "no gravity"},
      {with([](GravityRecord& r) { r.aiding.gravity->down = Eigen::Vector3d(0, 9.81, 0); }), "not a unit vector"},
      {with([](GravityRecord& r) { r.aiding.gravity->down = Eigen::Vector3d::Zero(); }), "not a unit vector (norm 0)"},
      {with([](GravityRecord& r) { r.aiding.gravity->down = Eigen::Vector3d(NAN, 1, 0); }), "not finite"},
      {with([](GravityRecord& r) { r.aiding.gravity->sigma = -0.1; }), "sigma"},
      {with([](GravityRecord& r) { r.aiding.gravity->sigma = INFINITY; }), "sigma"},
      {with([](GravityRecord& r) { r.T_cam_tag.translation().x() = NAN; }), "not finite"},
      {with([](GravityRecord& r) { r.stamp = NAN; }), "not finite"},
      {with([](GravityRecord& r) { r.aiding.depth = NAN; }), "depth"},
      {with(
           [](GravityRecord& r)
           {
             r.aiding.depth = 1.0;
             r.aiding.depth_sigma = -1.0;
           }),
       "depth"},
  };
  for (const auto& [record, expect] : bad)
  {
    std::string why;
    EXPECT_FALSE(est.add(record, &why)) << expect;
    EXPECT_NE(why.find(expect), std::string::npos) << "expected '" << expect << "' in: " << why;
  }
  EXPECT_EQ(est.size(), 1u);
  EXPECT_EQ(est.estimate({{0, Eigen::Isometry3d::Identity()}}).refused, bad.size());
  // A near-unit one is accepted (and normalised).
  EXPECT_TRUE(est.add(with([](GravityRecord& r) { r.aiding.gravity->down = Eigen::Vector3d(0, 1.005, 0); })));
  const GravityEstimate g = est.estimate({{0, Eigen::Isometry3d::Identity()}});
  ASSERT_TRUE(g.ok);
  EXPECT_LT((g.down - Eigen::Vector3d(0, 1, 0)).norm(), 1e-12);
  EXPECT_FALSE(g.has_depth);
}

TEST(GravityEstimator, CameraDepthUsesTheMount)
{
  // Camera (optical) 0.5 m ahead of and 0.2 m below the base origin, looking forward: base_link x forward, z up.
  const Eigen::Isometry3d T_base_cam = fromXyzYawPitchRoll(0.5, 0.0, -0.2, -M_PI / 2, 0.0, -M_PI / 2);
  // Level vehicle: down in the camera frame is the optical +y.
  const Eigen::Vector3d down_cam = T_base_cam.linear().transpose() * -Eigen::Vector3d::UnitZ();
  EXPECT_LT((down_cam - Eigen::Vector3d::UnitY()).norm(), 1e-4);
  EXPECT_NEAR(cameraDepth(3.0, down_cam, T_base_cam.inverse()), 3.2, 1e-4);
  // Pitched nose-down by 30 deg: the camera, 0.5 m ahead, is 0.25 m deeper, its 0.2 m drop 0.173 m.
  const Eigen::Matrix3d R_level_base = Eigen::AngleAxisd(30.0 * kDeg, Eigen::Vector3d::UnitY()).toRotationMatrix();
  const Eigen::Vector3d down_cam_pitched = (R_level_base * T_base_cam.linear()).transpose() * -Eigen::Vector3d::UnitZ();
  EXPECT_NEAR(cameraDepth(3.0, down_cam_pitched, T_base_cam.inverse()), 3.0 + 0.25 + 0.2 * std::cos(30.0 * kDeg), 1e-4);
}

// ---- the registrar -----------------------------------------------------------------------------------------------

constexpr double kSize = 0.224;

/// Pair frames like test::dwell, with the camera's gravity (white noise and a bias of the gravity-aligned frame) and
/// depth attached.
std::vector<PairFrame> aidedDwell(const std::vector<Eigen::Isometry3d>& tags, int parent, int child, int frames,
                                  const Eigen::Matrix3d& bias, double imu_sigma, double t0, std::mt19937& rng)
{
  const CameraModel camera = test::labCamera();
  const Eigen::Vector3d mid = 0.5 * (tags[parent].translation() + tags[child].translation());
  const Eigen::Vector3d normal = (tags[parent].linear().col(2) + tags[child].linear().col(2)).normalized();
  std::normal_distribution<double> j(0.0, 0.03), dn(0.0, 0.01);
  std::vector<PairFrame> out;
  for (int k = 0; k < frames; ++k)
  {
    const Eigen::Vector3d eye = mid + 1.4 * normal + Eigen::Vector3d(j(rng), j(rng), j(rng));
    const Eigen::Isometry3d T_true_cam = lookAt(eye, mid + Eigen::Vector3d(j(rng), j(rng), j(rng)));
    auto f =
        test::pairFrame(parent, tags[parent], child, tags[child], T_true_cam, kSize, camera, 0.3, rng, t0 + k / 30.0);
    if (!f)
    {
      continue;
    }
    GravityMeasurement g;
    g.down = randomRotation(imu_sigma, rng) * T_true_cam.linear().transpose() * bias * -Eigen::Vector3d::UnitZ();
    g.sigma = imu_sigma;
    f->aiding.gravity = g;
    f->aiding.depth = kReferenceDepth - (T_true_cam.translation() - tags[0].translation()).z() + dn(rng);
    f->aiding.depth_sigma = 0.01;
    out.push_back(*f);
  }
  return out;
}

TEST(RegistrarGravity, TheMapCarriesGravityOnlyWhenMeasured)
{
  const std::vector<Eigen::Isometry3d> tags = test::ringOfTags();
  const Eigen::Vector3d truth = tags[0].linear().transpose() * -Eigen::Vector3d::UnitZ();
  RegistrarParams p;
  p.tag_size = kSize;
  p.gravity.bias_sigma = 0.1 * kDeg;
  std::mt19937 rng(2027);
  const Eigen::Matrix3d bias = randomRotation(0.1 * kDeg, rng);

  // Without measurements: no gravity, and the saved text has no gravity key.
  Registrar plain(p);
  ASSERT_TRUE(plain.addPair(0, 1, test::dwell(0, tags[0], 1, tags[1], 15, kSize, test::labCamera(), 0.3, rng)).ok);
  EXPECT_FALSE(plain.gravity().ok);
  EXPECT_FALSE(plain.map().gravity);
  EXPECT_EQ(tagMapToYaml(plain.map()).find("\ngravity"), std::string::npos);

  Registrar r(p);
  double t = 0.0;
  for (int i = 0; i < 9; ++i)
  {
    const AddPairResult res = r.addPair(i, i + 1, aidedDwell(tags, i, i + 1, 30, bias, 0.2 * kDeg, t, rng));
    t += 3.0;
    ASSERT_TRUE(res.ok) << res.message;
    EXPECT_NE(res.message.find("gravity from"), std::string::npos) << res.message;
  }
  ASSERT_TRUE(r.gravity().ok) << r.gravity().error;
  ASSERT_TRUE(r.map().gravity);
  const double err = angle(r.map().gravity->down, truth);
  std::printf("registrar: gravity error %.4f deg, sigma %.4f deg, %u frames; depth error %.4f m, sigma %.4f m\n",
              err / kDeg, r.map().gravity->sigma / kDeg, r.map().gravity->frames,
              r.map().reference_depth ? r.map().reference_depth->depth - kReferenceDepth : NAN,
              r.map().reference_depth ? r.map().reference_depth->sigma : NAN);
  EXPECT_LT(err, 4.0 * r.map().gravity->sigma);
  EXPECT_LT(err, 0.4 * kDeg);
  EXPECT_GE(r.map().gravity->sigma, 0.1 * kDeg);
  EXPECT_LT(r.map().gravity->sigma, 0.5 * kDeg);
  EXPECT_GT(r.map().gravity->frames, 200u);
  ASSERT_TRUE(r.map().reference_depth);
  EXPECT_LT(std::abs(r.map().reference_depth->depth - kReferenceDepth), 4.0 * r.map().reference_depth->sigma);
  EXPECT_LT(std::abs(r.map().reference_depth->depth - kReferenceDepth), 0.05);
  // It survives the map file.
  TagMap back;
  std::string error;
  ASSERT_TRUE(tagMapFromYaml(tagMapToYaml(r.map()), "m.yaml", &back, &error)) << error;
  ASSERT_TRUE(back.gravity && back.reference_depth);
  EXPECT_LT(angle(back.gravity->down, r.map().gravity->down), 1e-10);

  // A failed pair changes nothing, reset forgets it.
  const Eigen::Vector3d before = r.map().gravity->down;
  EXPECT_FALSE(r.addPair(3, 3, {}).ok);
  EXPECT_LT((r.map().gravity->down - before).norm(), 1e-15);
  r.reset();
  EXPECT_FALSE(r.gravity().ok);
  EXPECT_FALSE(r.map().gravity);
}

}  // namespace
}  // namespace tagloc
