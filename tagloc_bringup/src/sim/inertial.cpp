#include "tagloc_bringup/inertial.h"

#include <algorithm>
#include <cmath>
#include <random>

#include "tagloc_localisation/se3.h"

namespace tagloc
{
namespace sim
{
namespace
{
/// Sample indices k with t_begin <= k / rate <= t_end.
std::pair<long, long> sampleRange(double t_begin, double t_end, double rate)
{
  const long k0 = static_cast<long>(std::ceil(t_begin * rate - 1e-9));
  const long k1 = static_cast<long>(std::floor(t_end * rate + 1e-9));
  return {k0, k1};
}
}  // namespace

RigidMotion rigidMotion(const Scene& scene, const Trajectory& trajectory, const Eigen::Isometry3d& T_base_x, double t)
{
  const Eigen::Isometry3d T_cam_x = invert(scene.T_base_cam) * T_base_x;
  auto pose = [&](double s) -> Eigen::Isometry3d { return trajectory.cameraPose(s) * T_cam_x; };
  RigidMotion m;
  m.T_scene_x = pose(t);
  const double duration = trajectory.duration();
  constexpr double kStepRotation = 1e-4;      // s; central difference error O(h^2), rounding ~1e-12 rad/s
  constexpr double kStepAcceleration = 1e-3;  // s; second difference rounding ~1e-9 m/s^2 at metres from the origin
  if (t < 0.0 || t > duration || duration < 2.0 * kStepAcceleration)
  {
    return m;  // the trajectory holds its end pose: at rest
  }
  // Stencils kept inside [0, duration] (the pose is clamped outside, which would halve the derivatives at the ends).
  const double cr = std::clamp(t, kStepRotation, duration - kStepRotation);
  const Eigen::Matrix3d R_minus = pose(cr - kStepRotation).linear();
  const Eigen::Matrix3d R_plus = pose(cr + kStepRotation).linear();
  m.angular_velocity = logRotation(R_minus.transpose() * R_plus) / (2.0 * kStepRotation);  // body (x) frame
  const double ca = std::clamp(t, kStepAcceleration, duration - kStepAcceleration);
  const Eigen::Vector3d p0 = pose(ca).translation();
  const Eigen::Vector3d p_minus = pose(ca - kStepAcceleration).translation();
  const Eigen::Vector3d p_plus = pose(ca + kStepAcceleration).translation();
  m.acceleration = (p_plus - 2.0 * p0 + p_minus) / (kStepAcceleration * kStepAcceleration);
  return m;
}

InertialSequence simulateInertial(const Scene& scene, const Trajectory& trajectory, double stamp_offset, double t_begin,
                                  double t_end, unsigned seed)
{
  InertialSequence out;
  const ImuSpec& spec = scene.imu;
  const double dt = 1.0 / spec.rate;
  const double gyro_sigma = spec.gyro_noise_density * std::sqrt(spec.rate);
  const double accel_sigma = spec.accel_noise_density * std::sqrt(spec.rate);
  out.covariances.orientation =
      Eigen::Vector3d(spec.attitude_noise * spec.attitude_noise + spec.attitude_error * spec.attitude_error,
                      spec.attitude_noise * spec.attitude_noise + spec.attitude_error * spec.attitude_error,
                      spec.yaw_noise * spec.yaw_noise);
  out.covariances.angular_velocity = Eigen::Vector3d::Constant(gyro_sigma * gyro_sigma);
  out.covariances.linear_acceleration = Eigen::Vector3d::Constant(accel_sigma * accel_sigma);
  out.covariances.fluid_pressure = scene.pressure.noise * scene.pressure.noise;

  // IMU: one generator, its draws in a fixed order per sample (whatever the sigmas), so a seed fixes every sample.
  std::mt19937 rng(seed * 2654435761u + 0x51ed270bu);
  std::normal_distribution<double> normal(0.0, 1.0);
  std::uniform_real_distribution<double> uniform(-M_PI, M_PI);
  auto gaussian3 = [&](double sigma) -> Eigen::Vector3d
  {
    const double x = normal(rng), y = normal(rng), z = normal(rng);
    return sigma * Eigen::Vector3d(x, y, z);
  };
  const double psi0 = uniform(rng);
  const double tilt_x = normal(rng), tilt_y = normal(rng);
  Eigen::Vector2d slow_tilt = spec.attitude_error * Eigen::Vector2d(tilt_x, tilt_y);  // from its stationary law
  Eigen::Vector3d gyro_bias = gaussian3(spec.gyro_bias);
  Eigen::Vector3d accel_bias = gaussian3(spec.accel_bias);
  double yaw_walk = 0.0;
  const double phi = std::exp(-dt / spec.attitude_time_constant);
  const double slow_tilt_step = spec.attitude_error * std::sqrt(std::max(0.0, 1.0 - phi * phi));
  const Eigen::Vector3d g_scene(0.0, 0.0, -kGravity);

  const auto [k0, k1] = sampleRange(t_begin, t_end, spec.rate);
  const double t_first = static_cast<double>(k0) / spec.rate;
  for (long k = k0; k <= k1; ++k)
  {
    const double t = static_cast<double>(k) / spec.rate;
    if (k > k0)
    {
      const double a = normal(rng), b = normal(rng);
      slow_tilt = phi * slow_tilt + slow_tilt_step * Eigen::Vector2d(a, b);
      yaw_walk += spec.yaw_random_walk * std::sqrt(dt) * normal(rng);
      gyro_bias += gaussian3(spec.gyro_bias_random_walk * std::sqrt(dt));
      accel_bias += gaussian3(spec.accel_bias_random_walk * std::sqrt(dt));
    }
    const Eigen::Vector3d white = gaussian3(1.0);
    const Eigen::Vector3d gyro_noise = gaussian3(gyro_sigma);
    const Eigen::Vector3d accel_noise = gaussian3(accel_sigma);

    const RigidMotion motion = rigidMotion(scene, trajectory, spec.T_base_imu, t);
    const Eigen::Matrix3d R_scene_imu = motion.T_scene_x.linear();
    ImuTruth truth;
    truth.t = t;
    truth.stamp = stamp_offset + t;
    truth.psi = psi0 + spec.yaw_drift * (t - t_first) + yaw_walk;
    truth.attitude_error = Eigen::Vector3d(slow_tilt.x() + spec.attitude_noise * white.x(),
                                           slow_tilt.y() + spec.attitude_noise * white.y(), spec.yaw_noise * white.z());
    const Eigen::Matrix3d R_G_imu = Eigen::AngleAxisd(truth.psi, Eigen::Vector3d::UnitZ()) * R_scene_imu;
    truth.q_scene_imu = Eigen::Quaterniond(R_scene_imu).normalized();
    truth.q_G_imu = Eigen::Quaterniond(R_G_imu).normalized();
    truth.angular_velocity = motion.angular_velocity;
    truth.linear_acceleration = R_scene_imu.transpose() * (motion.acceleration - g_scene);
    truth.gyro_bias = gyro_bias;
    truth.accel_bias = accel_bias;

    ImuSample sample;
    sample.t = t;
    sample.stamp = truth.stamp;
    sample.q_G_imu = Eigen::Quaterniond(expRotation(truth.attitude_error) * R_G_imu).normalized();
    sample.angular_velocity = truth.angular_velocity + gyro_bias + gyro_noise;
    sample.linear_acceleration = truth.linear_acceleration + accel_bias + accel_noise;
    out.imu.push_back(sample);
    out.imu_truth.push_back(truth);
  }

  // Pressure: its own generator, so that the IMU's settings do not change the pressure samples.
  std::mt19937 pressure_rng(seed * 40503u + 0x2545f491u);
  std::normal_distribution<double> pressure_normal(0.0, 1.0);
  const Eigen::Isometry3d T_cam_base = invert(scene.T_base_cam);
  const auto [j0, j1] = sampleRange(t_begin, t_end, scene.pressure.rate);
  for (long j = j0; j <= j1; ++j)
  {
    PressureSample p;
    p.t = static_cast<double>(j) / scene.pressure.rate;
    p.stamp = stamp_offset + p.t;
    const double z = (trajectory.cameraPose(p.t) * T_cam_base).translation().z();
    p.exact_depth = scene.water.surface_z - z;
    p.exact_pressure = scene.water.surface_pressure + scene.water.density * kGravity * std::max(0.0, p.exact_depth);
    p.fluid_pressure = p.exact_pressure + scene.pressure.offset + scene.pressure.noise * pressure_normal(pressure_rng);
    out.pressure.push_back(p);
  }
  return out;
}

InertialSequence simulateInertialForImages(const Scene& scene, const Trajectory& trajectory, double stamp_offset,
                                           double duration, unsigned seed)
{
  return simulateInertial(scene, trajectory, stamp_offset, -kInertialLeadIn, duration + kInertialLeadOut, seed);
}

}  // namespace sim
}  // namespace tagloc
