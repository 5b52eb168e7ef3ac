/**
 * @file attitude.h
 * @brief The vehicle's attitude sensor (ROS-free): a short history of IMU attitudes, interpolated at an image's
 * stamp, and the direction of gravity it gives in any frame rigidly attached to the IMU.
 *
 * Frames: G is the IMU's gravity-aligned frame (z up, against gravity; its yaw is arbitrary and may drift, so only
 * the direction of gravity is taken from it), imu the IMU's own frame (the Imu message's header frame_id). q_G_imu is
 * the orientation of imu in G (sensor_msgs/Imu::orientation). "Down" is the unit vector along gravity. Times in
 * seconds, angles in radians.
 */
#pragma once

#include <Eigen/Geometry>
#include <deque>
#include <optional>
#include <utility>

namespace tagloc
{
/// One attitude sample of the IMU.
struct AttitudeSample
{
  double stamp = 0.0;                                           ///< s
  Eigen::Quaterniond q_G_imu = Eigen::Quaterniond::Identity();  ///< orientation of imu in G (unit)
};

/// Direction of gravity measured in some frame, with its uncertainty.
struct GravityMeasurement
{
  Eigen::Vector3d down = -Eigen::Vector3d::UnitZ();  ///< unit vector along gravity, in the frame it is given in
  double sigma = 0.0;  ///< standard deviation of the direction about each axis normal to `down`, rad
};

/// Unit down vector in the imu frame from the orientation of imu in G: R_G_imu^T * (0, 0, -1).
Eigen::Vector3d downInImu(const Eigen::Quaterniond& q_G_imu);

/**
 * @brief Attitudes in time order, kept for `history` seconds behind the newest; interpolated (slerp) at any stamp that
 * lies between two samples at most `max_gap` apart, or within `max_gap` / 2 of the newest or oldest sample (taken as
 * it is). Not thread-safe.
 */
class AttitudeBuffer
{
public:
  explicit AttitudeBuffer(double history = 2.0, double max_gap = 0.1) : history_(history), max_gap_(max_gap) {}

  /// Adds a sample. Refused (false, nothing stored) when the orientation is not finite or far from unit (|q| outside
  /// 0.9..1.1) or the stamp is not newer than the newest sample's (out of order or repeated).
  bool add(const AttitudeSample& sample);

  /// q_G_imu at `stamp`, or nothing when no sample is close enough (see the class comment).
  std::optional<Eigen::Quaterniond> attitudeAt(double stamp) const;

  /// downInImu(attitudeAt(stamp)).
  std::optional<Eigen::Vector3d> downAt(double stamp) const;

  /// Stamp of the newest sample; nothing when empty.
  std::optional<double> newestStamp() const;

  void clear()
  {
    samples_.clear();
  }
  std::size_t size() const
  {
    return samples_.size();
  }

private:
  double history_;
  double max_gap_;
  std::deque<AttitudeSample> samples_;
};

/// Standard gravity, m/s^2 (the pressure-to-depth conversion).
constexpr double kStandardGravity = 9.80665;

/**
 * @brief Depth below the water surface of a pressure sensor: (pressure - surface_pressure) / (density * g), metres
 * (positive down). pressure and surface_pressure in Pa, density in kg/m^3 (> 0).
 */
inline double depthFromPressure(double pressure, double surface_pressure, double density)
{
  return (pressure - surface_pressure) / (density * kStandardGravity);
}

/**
 * @brief Scalar readings in time order (e.g. a pressure sensor's), with the semantics of AttitudeBuffer: kept for
 * `history` seconds behind the newest, interpolated linearly between two readings at most `max_gap` apart, or taken
 * as they are within `max_gap` / 2 of the newest or oldest. Not thread-safe.
 */
class ScalarBuffer
{
public:
  explicit ScalarBuffer(double history = 2.0, double max_gap = 0.2) : history_(history), max_gap_(max_gap) {}

  /// Adds a reading; refused (false) when the value or stamp is not finite or the stamp not newer than the newest.
  bool add(double stamp, double value);

  /// The value at `stamp`, or nothing when no reading is close enough.
  std::optional<double> valueAt(double stamp) const;

  /// Stamp of the newest reading; nothing when empty.
  std::optional<double> newestStamp() const;

  void clear()
  {
    samples_.clear();
  }
  std::size_t size() const
  {
    return samples_.size();
  }

private:
  double history_;
  double max_gap_;
  std::deque<std::pair<double, double>> samples_;  ///< (stamp, value)
};

}  // namespace tagloc
