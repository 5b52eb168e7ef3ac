/**
 * The simulated IMU and pressure sensor (tagloc_bringup/inertial.h) against the exact trajectories: gravity in the
 * IMU frame within the configured attitude noise, angular velocity that integrates to the trajectory's rotation,
 * specific force at rest equal to gravity, depth from the pressure, determinism per seed and the scene keys' defaults.
 */
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <string>
#include <vector>

#include "tagloc_bringup/inertial.h"
#include "tagloc_bringup/scene.h"
#include "tagloc_bringup/trajectory.h"
#include "tagloc_localisation/attitude.h"
#include "tagloc_localisation/se3.h"

namespace tagloc
{
namespace sim
{
namespace
{
constexpr double kDeg = M_PI / 180.0;

Scene bundled(const std::string& name)
{
  Scene scene;
  std::string error;
  EXPECT_TRUE(loadScene(resolveScenePath(name), &scene, &error)) << error;
  return scene;
}

/// A camera that does not move (pose held for `duration` s).
class StillTrajectory : public Trajectory
{
public:
  StillTrajectory(const Eigen::Isometry3d& T_scene_cam, double duration) : T_(T_scene_cam), duration_(duration) {}
  Eigen::Isometry3d cameraPose(double) const override
  {
    return T_;
  }
  double duration() const override
  {
    return duration_;
  }

private:
  Eigen::Isometry3d T_;
  double duration_;
};

/// A camera on a horizontal circle of radius r at angular rate w, turning with it: analytic derivatives.
class CircleTrajectory : public Trajectory
{
public:
  CircleTrajectory(double r, double w, double z, double duration) : r_(r), w_(w), z_(z), duration_(duration) {}
  Eigen::Isometry3d cameraPose(double t) const override
  {
    t = std::clamp(t, 0.0, duration_);
    Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
    T.linear() = Eigen::AngleAxisd(w_ * t, Eigen::Vector3d::UnitZ()) * R0();
    T.translation() = Eigen::Vector3d(r_ * std::cos(w_ * t), r_ * std::sin(w_ * t), z_);
    return T;
  }
  double duration() const override
  {
    return duration_;
  }
  static Eigen::Matrix3d R0()
  {
    return rotationFromRollPitchYaw(-1.4, 0.2, 0.3);  // some tilted optical frame
  }
  double r_, w_, z_, duration_;
};

Eigen::Vector3d downOfExact(const Scene& scene, const Trajectory& traj, double t)
{
  const Eigen::Matrix3d R_scene_imu = (traj.cameraPose(t) * invert(scene.T_base_cam) * scene.imu.T_base_imu).linear();
  return R_scene_imu.transpose() * Eigen::Vector3d(0.0, 0.0, -1.0);
}

double angleBetween(const Eigen::Vector3d& a, const Eigen::Vector3d& b)
{
  return std::atan2(a.cross(b).norm(), a.dot(b));
}

const char* kMinimalScene =
    "format: tagloc_scene/1\n"
    "name: minimal\n"
    "camera: {width: 640, height: 480, fx: 500, fy: 500, cx: 320, cy: 240}\n"
    "tags:\n"
    "  - {id: 0, position: [0, 0, 1], rpy: [1.5708, 0, 0]}\n"
    "  - {id: 1, position: [1, 0, 1], rpy: [1.5708, 0, 0]}\n"
    "surfaces:\n"
    "  - {type: box_inside, min: [-3, -3, 0], max: [3, 3, 2.4]}\n";
}  // namespace

// A scene without the sensor blocks gets the documented defaults; the blocks are parsed and checked key by key.
TEST(SimInertial, SceneDefaultsAndKeys)
{
  Scene s;
  std::string error;
  ASSERT_TRUE(sceneFromYaml(kMinimalScene, "minimal.yaml", &s, &error)) << error;
  const ImuSpec d;
  EXPECT_EQ(s.imu.rate, 100.0);
  EXPECT_EQ(s.imu.mount, std::vector<double>(6, 0.0));
  EXPECT_TRUE(s.imu.T_base_imu.isApprox(Eigen::Isometry3d::Identity()));
  EXPECT_EQ(s.imu.attitude_noise, d.attitude_noise);
  EXPECT_NEAR(s.imu.attitude_noise, 0.1 * kDeg, 1e-12);
  EXPECT_NEAR(s.imu.gyro_bias, 0.2 * kDeg, 1e-12);
  EXPECT_NEAR(s.imu.yaw_drift, kDeg / 60.0, 1e-12);
  EXPECT_EQ(s.imu.attitude_time_constant, 60.0);
  EXPECT_EQ(s.water.surface_z, 2.4);  // the top of the room
  EXPECT_EQ(s.water.density, 1025.0);
  EXPECT_EQ(s.water.surface_pressure, 101325.0);
  EXPECT_EQ(s.pressure.rate, 20.0);
  EXPECT_EQ(s.pressure.noise, 150.0);
  EXPECT_EQ(s.pressure.offset, 0.0);

  const std::string with = std::string(kMinimalScene) +
                           "imu: {rate: 200, mount: [0.1, -0.02, 0.05, 1.5708, 0, 0], gyro_bias: 0.001}\n"
                           "water: {surface_z: 5.0, density: 1000}\n"
                           "pressure: {rate: 10, noise: 50, offset: -120}\n";
  ASSERT_TRUE(sceneFromYaml(with, "with.yaml", &s, &error)) << error;
  EXPECT_EQ(s.imu.rate, 200.0);
  EXPECT_EQ(s.imu.gyro_bias, 0.001);
  EXPECT_TRUE(s.imu.T_base_imu.isApprox(fromXyzYawPitchRoll(0.1, -0.02, 0.05, 1.5708, 0, 0)));
  EXPECT_NEAR((s.imu.T_base_imu.linear() * Eigen::Vector3d::UnitX() - Eigen::Vector3d::UnitY()).norm(), 0.0, 1e-4);
  EXPECT_EQ(s.water.surface_z, 5.0);
  EXPECT_EQ(s.water.density, 1000.0);
  EXPECT_EQ(s.pressure.rate, 10.0);
  EXPECT_EQ(s.pressure.offset, -120.0);

  const std::vector<std::pair<std::string, std::string>> bad = {
      {"imu: {rate: 0}\n", "bad.yaml: imu.rate"},
      {"imu: {mount: [0, 0, 0]}\n", "bad.yaml: imu.mount"},
      {"imu: {attitude_noise: -0.1}\n", "bad.yaml: imu.attitude_noise"},
      {"imu: 5\n", "bad.yaml: imu: must be a map"},
      {"water: {density: 10}\n", "bad.yaml: water.density"},
      {"pressure: {noise: abc}\n", "bad.yaml: pressure.noise"},
  };
  for (const auto& [extra, message] : bad)
  {
    EXPECT_FALSE(sceneFromYaml(std::string(kMinimalScene) + extra, "bad.yaml", &s, &error)) << extra;
    EXPECT_NE(error.find(message), std::string::npos) << error;
  }
}

// The numerical derivatives of rigidMotion against the analytic ones of a circle.
TEST(SimInertial, RigidMotionMatchesAnalyticCircle)
{
  Scene scene = bundled("lab");
  const double r = 1.5, w = 0.8;
  const CircleTrajectory circle(r, w, 1.0, 20.0);
  for (double t : {0.0, 0.37, 5.0, 12.34, 20.0})
  {
    const RigidMotion m = rigidMotion(scene, circle, scene.T_base_cam, t);  // frame x = the camera
    EXPECT_TRUE(m.T_scene_x.isApprox(circle.cameraPose(t), 1e-12));
    const Eigen::Vector3d a(-w * w * r * std::cos(w * t), -w * w * r * std::sin(w * t), 0.0);
    // at the ends the stencil is moved 1 ms inside the trajectory: the acceleration 1 ms later
    const bool end = t == 0.0 || t == 20.0;
    EXPECT_LT((m.acceleration - a).norm(), end ? 2e-3 * w * w * w * r : 1e-5) << t;
    const Eigen::Vector3d omega_cam = circle.cameraPose(t).linear().transpose() * Eigen::Vector3d(0, 0, w);
    EXPECT_LT((m.angular_velocity - omega_cam).norm(), 1e-8) << t;
  }
  const RigidMotion before = rigidMotion(scene, circle, scene.T_base_cam, -0.5);  // held pose: at rest
  EXPECT_EQ(before.angular_velocity.norm(), 0.0);
  EXPECT_EQ(before.acceleration.norm(), 0.0);
}

// Gravity's direction in the IMU frame from the simulated orientation matches the exact one within the configured
// attitude noise (white + slow error; the yaw of G is free), through the tank's non-identity IMU mount.
TEST(SimInertial, GravityDirectionWithinAttitudeNoise)
{
  const Scene scene = bundled("tank");
  ASSERT_FALSE(scene.imu.T_base_imu.isApprox(Eigen::Isometry3d::Identity()));
  std::string error;
  const auto reg = RegistrationSequence::create(scene, &error);
  ASSERT_TRUE(reg) << error;
  const double sigma_axis = std::hypot(scene.imu.attitude_noise, scene.imu.attitude_error);
  const double expected_rms = std::sqrt(2.0) * sigma_axis;  // angle of a 2-D tilt error
  double sum2 = 0.0, worst = 0.0, exact_worst = 0.0, mount_ignored = 0.0;
  std::size_t n = 0;
  for (unsigned seed = 1; seed <= 12; ++seed)
  {
    const InertialSequence seq = simulateInertialForImages(scene, *reg, 1000.0, reg->duration(), seed);
    ASSERT_EQ(seq.imu.size(), seq.imu_truth.size());
    for (std::size_t k = 0; k < seq.imu.size(); ++k)
    {
      const double t = seq.imu[k].t;
      const Eigen::Vector3d down = downInImu(seq.imu[k].q_G_imu);
      const Eigen::Vector3d exact = downOfExact(scene, *reg, t);
      const double e = angleBetween(down, exact);
      sum2 += e * e;
      worst = std::max(worst, e);
      exact_worst = std::max(exact_worst, angleBetween(downInImu(seq.imu_truth[k].q_G_imu), exact));
      const Eigen::Matrix3d R_scene_base = (reg->cameraPose(t) * invert(scene.T_base_cam)).linear();
      mount_ignored = std::max(mount_ignored, angleBetween(down, R_scene_base.transpose() * -Eigen::Vector3d::UnitZ()));
      ++n;
    }
    EXPECT_NEAR(seq.covariances.orientation.x(), sigma_axis * sigma_axis, 1e-15);
    EXPECT_NEAR(seq.covariances.orientation.z(), scene.imu.yaw_noise * scene.imu.yaw_noise, 1e-15);
  }
  const double rms = std::sqrt(sum2 / n);
  std::printf(
      "tank registration, 12 seeds, %zu samples: gravity direction error RMS %.3f deg (expected %.3f), max "
      "%.3f deg; exact %.2g rad; mount ignored would be %.1f deg\n",
      n, rms / kDeg, expected_rms / kDeg, worst / kDeg, exact_worst, mount_ignored / kDeg);
  EXPECT_GT(rms, 0.5 * expected_rms);
  EXPECT_LT(rms, 2.0 * expected_rms);
  EXPECT_LT(worst, 6.0 * sigma_axis);
  EXPECT_LT(exact_worst, 1e-9);
  EXPECT_GT(mount_ignored, 10.0 * sigma_axis);  // the mount matters: the check above would see a wrong frame
}

// The yaw of G drifts by yaw_drift (plus its random walk) and is otherwise free; the orientation differs from the
// exact one about G's z only by the yaw noise.
TEST(SimInertial, YawDriftsAsConfigured)
{
  Scene scene = bundled("lab");
  const StillTrajectory still(lookAt(Eigen::Vector3d(1, 1, 1), Eigen::Vector3d(2, 3, 0.5)), 600.0);
  const InertialSequence seq = simulateInertial(scene, still, 0.0, 0.0, 600.0, 3);
  const double drift = seq.imu_truth.back().psi - seq.imu_truth.front().psi;
  const double walk_sigma = scene.imu.yaw_random_walk * std::sqrt(600.0);
  std::printf("600 s: yaw drift %.3f deg (linear part %.3f, random walk sigma %.3f)\n", drift / kDeg,
              scene.imu.yaw_drift * 600.0 / kDeg, walk_sigma / kDeg);
  EXPECT_NEAR(drift, scene.imu.yaw_drift * 600.0, 5.0 * walk_sigma);
  EXPECT_GT(std::abs(drift), 5.0 * walk_sigma);  // the linear drift is there
  double sum2 = 0.0;
  for (std::size_t k = 0; k < seq.imu.size(); ++k)
  {
    // R_G_meas = Exp(e) Rz(psi) R_scene_imu: the yaw of R_G_meas R_scene_imu^T minus psi is e_z (first order).
    const Eigen::Matrix3d R_G_scene =
        seq.imu[k].q_G_imu.toRotationMatrix() * seq.imu_truth[k].q_scene_imu.toRotationMatrix().transpose();
    const double yaw = rollPitchYawOf(R_G_scene).z();
    const double d = std::remainder(yaw - seq.imu_truth[k].psi, 2.0 * M_PI);
    sum2 += d * d;
  }
  const double rms = std::sqrt(sum2 / seq.imu.size());
  EXPECT_GT(rms, 0.5 * scene.imu.yaw_noise);
  EXPECT_LT(rms, 2.0 * scene.imu.yaw_noise);
}

// Integrating the angular velocity (minus the known bias) over 1 s reproduces the rotation of the IMU frame along
// the tank's sequences; the exact angular velocity does so to the integration's own error.
TEST(SimInertial, AngularVelocityIntegratesToTheRotation)
{
  const Scene scene = bundled("tank");
  std::string error;
  const auto reg = RegistrationSequence::create(scene, &error);
  const auto loc = LocalisationPath::create(scene, &error);
  ASSERT_TRUE(reg && loc) << error;
  const double dt = 1.0 / scene.imu.rate;
  const int steps = static_cast<int>(std::lround(scene.imu.rate));  // 1 s
  // white noise integrated over 1 s by the trapezoid rule, per axis
  const double sigma_axis = scene.imu.gyro_noise_density * std::sqrt(scene.imu.rate) * dt * std::sqrt(steps - 0.5);
  double exact_worst = 0.0, sum2 = 0.0, worst = 0.0, biased_min = 1e9;
  int windows = 0;
  unsigned seed = 1;
  for (const Trajectory* traj : {static_cast<const Trajectory*>(&*reg), static_cast<const Trajectory*>(&*loc)})
  {
    const InertialSequence seq = simulateInertial(scene, *traj, 0.0, 0.0, traj->duration(), seed++);
    for (std::size_t k0 = 0; k0 + steps < seq.imu.size(); k0 += steps / 2)
    {
      Eigen::Matrix3d R_exact = Eigen::Matrix3d::Identity(), R_meas = Eigen::Matrix3d::Identity(),
                      R_biased = Eigen::Matrix3d::Identity();
      for (std::size_t k = k0; k < k0 + steps; ++k)
      {
        const ImuTruth& a = seq.imu_truth[k];
        const ImuTruth& b = seq.imu_truth[k + 1];
        const Eigen::Vector3d w_exact = 0.5 * (a.angular_velocity + b.angular_velocity);
        const Eigen::Vector3d w_meas =
            0.5 * (seq.imu[k].angular_velocity - a.gyro_bias + seq.imu[k + 1].angular_velocity - b.gyro_bias);
        const Eigen::Vector3d w_biased = 0.5 * (seq.imu[k].angular_velocity + seq.imu[k + 1].angular_velocity);
        R_exact = R_exact * fromVector((Vector6d() << 0, 0, 0, w_exact * dt).finished()).linear();
        R_meas = R_meas * fromVector((Vector6d() << 0, 0, 0, w_meas * dt).finished()).linear();
        R_biased = R_biased * fromVector((Vector6d() << 0, 0, 0, w_biased * dt).finished()).linear();
      }
      const Eigen::Matrix3d R_truth = seq.imu_truth[k0].q_scene_imu.toRotationMatrix().transpose() *
                                      seq.imu_truth[k0 + steps].q_scene_imu.toRotationMatrix();
      const double e_exact = rotationAngle(R_exact.transpose() * R_truth);
      const double e = rotationAngle(R_meas.transpose() * R_truth);
      exact_worst = std::max(exact_worst, e_exact);
      sum2 += e * e;
      worst = std::max(worst, e);
      biased_min = std::min(biased_min, rotationAngle(R_biased.transpose() * R_truth));
      ++windows;
    }
  }
  const double rms = std::sqrt(sum2 / windows);
  const double expected_rms = std::sqrt(3.0) * sigma_axis;
  std::printf(
      "tank, %d windows of 1 s: exact angular velocity integrates within %.2g rad; measured minus bias: RMS "
      "%.3g rad (expected %.3g), max %.3g; with the bias at least %.3g rad\n",
      windows, exact_worst, rms, expected_rms, worst, biased_min);
  // the trapezoid rule's own error (largest in the fast minimum-jerk moves) stays below the noise's sigma
  EXPECT_LT(exact_worst, sigma_axis);
  EXPECT_GT(rms, 0.5 * expected_rms);
  EXPECT_LT(rms, 2.0 * expected_rms);
  EXPECT_LT(worst, 6.0 * sigma_axis + exact_worst);
  EXPECT_GT(biased_min, worst);  // without subtracting it, the gyro bias shows in every window
}

// A vehicle at rest measures the specific force -g in the IMU frame (up, 9.80665 m/s^2): exact and on average.
TEST(SimInertial, SpecificForceAtRestIsGravity)
{
  const Scene scene = bundled("tank");
  const StillTrajectory still(lookAt(Eigen::Vector3d(0.5, -0.3, 1.2), Eigen::Vector3d(2, 1, 0.3)), 60.0);
  const InertialSequence seq = simulateInertial(scene, still, 0.0, 0.0, 60.0, 9);
  const Eigen::Vector3d up_imu = -downOfExact(scene, still, 0.0);
  Eigen::Vector3d mean = Eigen::Vector3d::Zero();
  Eigen::Vector3d gyro_mean = Eigen::Vector3d::Zero();
  for (std::size_t k = 0; k < seq.imu.size(); ++k)
  {
    EXPECT_LT((seq.imu_truth[k].linear_acceleration - kGravity * up_imu).norm(), 1e-9);
    EXPECT_EQ(seq.imu_truth[k].angular_velocity.norm(), 0.0);
    mean += seq.imu[k].linear_acceleration - seq.imu_truth[k].accel_bias;
    gyro_mean += seq.imu[k].angular_velocity - seq.imu_truth[k].gyro_bias;
  }
  const double n = static_cast<double>(seq.imu.size());
  mean /= n;
  gyro_mean /= n;
  const double accel_sigma_mean = scene.imu.accel_noise_density * std::sqrt(scene.imu.rate) / std::sqrt(n);
  const double gyro_sigma_mean = scene.imu.gyro_noise_density * std::sqrt(scene.imu.rate) / std::sqrt(n);
  EXPECT_LT((mean - kGravity * up_imu).cwiseAbs().maxCoeff(), 5.0 * accel_sigma_mean);
  EXPECT_LT(gyro_mean.cwiseAbs().maxCoeff(), 5.0 * gyro_sigma_mean);
  // the biases are there: the plain average is off by about accel_bias
  Eigen::Vector3d raw = Eigen::Vector3d::Zero();
  for (const ImuSample& s : seq.imu)
  {
    raw += s.linear_acceleration;
  }
  raw /= n;
  EXPECT_NEAR((raw - kGravity * up_imu - seq.imu_truth.front().accel_bias).norm(), 0.0,
              10.0 * scene.imu.accel_bias_random_walk * std::sqrt(60.0) + 10.0 * accel_sigma_mean);
  EXPECT_GT(seq.imu_truth.front().accel_bias.norm(), 1e-3);
}

// The pressure gives the exact depth of base_link within the configured noise (after the offset).
TEST(SimInertial, PressureDepthMatchesExactDepth)
{
  const Scene scene = bundled("tank");
  std::string error;
  const auto loc = LocalisationPath::create(scene, &error);
  ASSERT_TRUE(loc) << error;
  const double rho_g = scene.water.density * kGravity;
  double sum = 0.0, sum2 = 0.0;
  std::size_t n = 0;
  for (unsigned seed = 1; seed <= 5; ++seed)
  {
    const InertialSequence seq = simulateInertialForImages(scene, *loc, 2000.0, loc->duration(), seed);
    ASSERT_EQ(seq.pressure.size(), static_cast<std::size_t>(std::lround(
                                       (loc->duration() + kInertialLeadIn + kInertialLeadOut) * scene.pressure.rate)) +
                                       1);
    EXPECT_NEAR(seq.covariances.fluid_pressure, scene.pressure.noise * scene.pressure.noise, 1e-9);
    for (const PressureSample& p : seq.pressure)
    {
      const double z = (loc->cameraPose(p.t) * invert(scene.T_base_cam)).translation().z();
      EXPECT_NEAR(p.exact_depth, scene.water.surface_z - z, 1e-12);
      ASSERT_GT(p.exact_depth, 0.0);
      EXPECT_NEAR(p.stamp, 2000.0 + p.t, 1e-9);
      const double depth = (p.fluid_pressure - scene.pressure.offset - scene.water.surface_pressure) / rho_g;
      sum += depth - p.exact_depth;
      sum2 += (depth - p.exact_depth) * (depth - p.exact_depth);
      ++n;
    }
  }
  const double sigma = scene.pressure.noise / rho_g;
  const double mean = sum / n, rms = std::sqrt(sum2 / n);
  std::printf("tank localisation, %zu pressure samples: depth error mean %.2f mm, RMS %.2f mm (noise %.2f mm)\n", n,
              mean * 1e3, rms * 1e3, sigma * 1e3);
  EXPECT_LT(std::abs(mean), 5.0 * sigma / std::sqrt(static_cast<double>(n)));
  EXPECT_GT(rms, 0.8 * sigma);
  EXPECT_LT(rms, 1.2 * sigma);
  EXPECT_NE(scene.pressure.offset, 0.0);  // the bundled scenes exercise the offset

  // above the surface the sensor reads the surface pressure
  Scene dry = scene;
  dry.water.surface_z = -1.0;
  dry.pressure.noise = 0.0;
  const InertialSequence air = simulateInertial(dry, *loc, 0.0, 0.0, 2.0, 1);
  for (const PressureSample& p : air.pressure)
  {
    EXPECT_LT(p.exact_depth, 0.0);
    EXPECT_EQ(p.fluid_pressure, dry.water.surface_pressure + dry.pressure.offset);
  }
}

// Samples on the rate grids aligned with the images, same seed -> identical, other seed -> different.
TEST(SimInertial, GridsAndDeterminism)
{
  const Scene scene = bundled("lab");
  std::string error;
  const auto loc = LocalisationPath::create(scene, &error);
  ASSERT_TRUE(loc) << error;
  const InertialSequence a = simulateInertialForImages(scene, *loc, 2000.0, loc->duration(), 7);
  const InertialSequence b = simulateInertialForImages(scene, *loc, 2000.0, loc->duration(), 7);
  const InertialSequence c = simulateInertialForImages(scene, *loc, 2000.0, loc->duration(), 8);
  ASSERT_EQ(a.imu.size(), static_cast<std::size_t>(std::lround((loc->duration() + 1.1) * scene.imu.rate)) + 1);
  EXPECT_NEAR(a.imu.front().stamp, 2000.0 - kInertialLeadIn, 1e-9);
  EXPECT_GE(a.imu.back().t, loc->duration());
  // every 10 Hz image stamp has an IMU sample at exactly its time
  for (unsigned k = 0; k <= 340; k += 17)
  {
    const double t = k / 10.0;
    EXPECT_TRUE(std::any_of(a.imu.begin(), a.imu.end(), [&](const ImuSample& s) { return s.t == t; })) << t;
  }
  ASSERT_EQ(a.imu.size(), b.imu.size());
  ASSERT_EQ(a.imu.size(), c.imu.size());
  std::size_t differ = 0;
  for (std::size_t k = 0; k < a.imu.size(); ++k)
  {
    EXPECT_EQ(a.imu[k].q_G_imu.coeffs(), b.imu[k].q_G_imu.coeffs());
    EXPECT_EQ(a.imu[k].angular_velocity, b.imu[k].angular_velocity);
    EXPECT_EQ(a.imu[k].linear_acceleration, b.imu[k].linear_acceleration);
    EXPECT_EQ(a.imu[k].stamp, c.imu[k].stamp);
    EXPECT_EQ(a.imu_truth[k].angular_velocity, c.imu_truth[k].angular_velocity);  // the truth does not depend on it
    differ += a.imu[k].angular_velocity != c.imu[k].angular_velocity &&
              a.imu[k].linear_acceleration != c.imu[k].linear_acceleration &&
              !a.imu[k].q_G_imu.coeffs().isApprox(c.imu[k].q_G_imu.coeffs());
  }
  EXPECT_EQ(differ, a.imu.size());
  ASSERT_EQ(a.pressure.size(), c.pressure.size());
  std::size_t pressure_differ = 0;
  for (std::size_t k = 0; k < a.pressure.size(); ++k)
  {
    EXPECT_EQ(a.pressure[k].fluid_pressure, b.pressure[k].fluid_pressure);
    pressure_differ += a.pressure[k].fluid_pressure != c.pressure[k].fluid_pressure;
  }
  EXPECT_EQ(pressure_differ, a.pressure.size());
}

}  // namespace sim
}  // namespace tagloc
