/**
 * @file inertial.h
 * @brief Simulated vehicle sensors (ROS-free): an attitude IMU (a consumer MEMS AHRS) and a pressure (depth) sensor,
 * generated from the exact camera trajectory of a synthetic sequence.
 *
 * Frames: `scene` is the scene's fixed frame (z up, gravity along -z); base_link is the vehicle (REP-103 body),
 * T_scene_base = T_scene_cam * T_base_cam^-1; imu_link is the IMU frame, mounted on base_link by T_base_imu (the
 * scene's `imu.mount`). G is the IMU's own gravity-aligned frame (z up) whose yaw differs from the scene frame's by a
 * seeded random offset and a slow drift (no magnetometer): R_G_imu = Exp(e) * Rz(psi(t)) * R_scene_imu, with e the
 * AHRS's attitude error (rotation vector in G) and psi the yaw of the scene frame in G. The pressure sensor sits at the
 * base_link origin. Times t are seconds of sequence time (stamp = Scene::start_time + start offset + t, as the images);
 * lengths in metres, angles in radians, pressures in pascal.
 *
 * Noise model (every process seeded with std::mt19937, independent per axis):
 *  - attitude: e_x, e_y (tilt) = white noise (attitude_noise) + first-order Gauss-Markov error (stationary standard
 *    deviation attitude_error, time constant attitude_time_constant, started from its stationary distribution);
 *    e_z = white noise (yaw_noise); psi(t) = psi0 (uniform in [-pi, pi)) + yaw_drift * (t - t_first) + a random walk
 *    (yaw_random_walk).
 *  - angular velocity (imu frame) = exact + bias + white noise; bias = constant drawn per axis N(0, gyro_bias^2) plus
 *    a random walk (gyro_bias_random_walk); white noise standard deviation gyro_noise_density * sqrt(rate).
 *  - linear acceleration = exact specific force R_scene_imu^T (a - g) (g = (0, 0, -kGravity) in the scene, a the
 *    second derivative of the imu_link origin's position) + bias + white noise, the same model with the accel_*
 *    parameters.
 *  - pressure = surface_pressure + density * kGravity * max(depth, 0) + offset + white noise (pressure noise),
 *    depth = surface_z - z of the base_link origin in the scene frame (above the surface the sensor reads
 *    surface_pressure).
 * The trajectories hold their end poses outside [0, duration]: samples there see a vehicle at rest.
 */
#pragma once

#include <Eigen/Geometry>
#include <vector>

#include "tagloc_bringup/scene.h"
#include "tagloc_bringup/trajectory.h"

namespace tagloc
{
namespace sim
{
/// Standard gravity, m/s^2 (magnitude of g in the scene frame, along -z).
constexpr double kGravity = 9.80665;

/// IMU samples start this long before the first image (s) and end this long after the last one, so that a consumer
/// can interpolate the attitude at every image stamp and settle before the first one.
constexpr double kInertialLeadIn = 1.0;
constexpr double kInertialLeadOut = 0.1;

/// One measured IMU sample (what goes into sensor_msgs/Imu).
struct ImuSample
{
  double t = 0.0;                                                 ///< s of sequence time
  double stamp = 0.0;                                             ///< s on the simulation clock
  Eigen::Quaterniond q_G_imu = Eigen::Quaterniond::Identity();    ///< orientation of imu_link in G (unit)
  Eigen::Vector3d angular_velocity = Eigen::Vector3d::Zero();     ///< rad/s, imu frame
  Eigen::Vector3d linear_acceleration = Eigen::Vector3d::Zero();  ///< specific force, m/s^2, imu frame
};

/// The exact values behind one ImuSample (same t and stamp), for tests and the ground-truth topic.
struct ImuTruth
{
  double t = 0.0;
  double stamp = 0.0;
  Eigen::Quaterniond q_scene_imu = Eigen::Quaterniond::Identity();  ///< exact orientation of imu_link in scene
  Eigen::Quaterniond q_G_imu = Eigen::Quaterniond::Identity();      ///< exact orientation in G (the sample's yaw psi)
  double psi = 0.0;                                                 ///< rad, yaw of the scene frame in G
  Eigen::Vector3d attitude_error = Eigen::Vector3d::Zero();         ///< e (rotation vector in G), rad
  Eigen::Vector3d angular_velocity = Eigen::Vector3d::Zero();       ///< exact, rad/s, imu frame
  Eigen::Vector3d linear_acceleration = Eigen::Vector3d::Zero();    ///< exact specific force, m/s^2, imu frame
  Eigen::Vector3d gyro_bias = Eigen::Vector3d::Zero();              ///< rad/s, in the sample
  Eigen::Vector3d accel_bias = Eigen::Vector3d::Zero();             ///< m/s^2, in the sample
};

/// One pressure sample (what goes into sensor_msgs/FluidPressure).
struct PressureSample
{
  double t = 0.0;
  double stamp = 0.0;
  double fluid_pressure = 0.0;  ///< measured, Pa
  double exact_pressure = 0.0;  ///< without offset and noise, Pa
  double exact_depth = 0.0;     ///< surface_z - z of base_link, m (negative above the surface)
};

/// Variances of the messages' fields (sensor_msgs/Imu covariances are diagonal, row-major 3x3).
struct InertialCovariances
{
  Eigen::Vector3d orientation = Eigen::Vector3d::Zero();       ///< rad^2 about G's x, y, z (yaw: its white noise only)
  Eigen::Vector3d angular_velocity = Eigen::Vector3d::Zero();  ///< (rad/s)^2 per axis (white noise only)
  Eigen::Vector3d linear_acceleration = Eigen::Vector3d::Zero();  ///< (m/s^2)^2 per axis (white noise only)
  double fluid_pressure = 0.0;                                    ///< Pa^2 (white noise only)
};

struct InertialSequence
{
  std::vector<ImuSample> imu;
  std::vector<ImuTruth> imu_truth;  ///< one per imu sample
  std::vector<PressureSample> pressure;
  InertialCovariances covariances;
};

/// Exact motion of a frame rigidly attached to the vehicle at sequence time t (derivatives of the trajectory).
struct RigidMotion
{
  Eigen::Isometry3d T_scene_x = Eigen::Isometry3d::Identity();
  Eigen::Vector3d angular_velocity = Eigen::Vector3d::Zero();  ///< rad/s, in frame x
  Eigen::Vector3d acceleration = Eigen::Vector3d::Zero();      ///< second derivative of x's origin, scene frame
};

/**
 * @brief Pose, angular velocity and acceleration of the frame x (pose T_base_x in base_link) along the trajectory at
 * t, by central differences of the trajectory (step 1e-4 s, taken inside [0, duration]; zero rates outside, where the
 * trajectory holds its end pose).
 */
RigidMotion rigidMotion(const Scene& scene, const Trajectory& trajectory, const Eigen::Isometry3d& T_base_x, double t);

/**
 * @brief Simulates the IMU and the pressure sensor of the scene along the trajectory, from t_begin to t_end (sequence
 * time, s) on grids of the IMU rate and the pressure rate aligned with t = 0 (every image stamp k / fps that is a
 * multiple of the sample period has an IMU sample at exactly its stamp).
 * @param stamp_offset stamp = stamp_offset + t (Scene::start_time + the sequence's start offset)
 * @param seed seeds every random process; the same scene, trajectory, times and seed give identical samples
 */
InertialSequence simulateInertial(const Scene& scene, const Trajectory& trajectory, double stamp_offset, double t_begin,
                                  double t_end, unsigned seed);

/// simulateInertial over the span of a sequence's images (0 .. duration) plus the lead-in and lead-out.
InertialSequence simulateInertialForImages(const Scene& scene, const Trajectory& trajectory, double stamp_offset,
                                           double duration, unsigned seed);

}  // namespace sim
}  // namespace tagloc
