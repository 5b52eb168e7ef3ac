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
#include <algorithm>
#include <cmath>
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

/**
 * @brief What the attitude sensor says of the camera's orientation in the world frame for one image (the fused
 * localiser's prior, fused_pose.h). Gravity's direction pins the camera's tilt (rotation about the two axes normal to
 * down; it separates the planar branches of a single far tag whose mirror axis is not vertical); the heading, when the
 * IMU's yaw has been tied to the world's (AttitudeAiding), pins the rotation about down, with a sigma that grows as the
 * IMU's yaw drifts. Never the position.
 */
struct AttitudePrior
{
  Eigen::Vector3d down_world = -Eigen::Vector3d::UnitZ();  ///< unit, world frame (the map's gravity)
  Eigen::Vector3d down_cam = -Eigen::Vector3d::UnitZ();    ///< unit, camera optical frame (measured)
  double tilt_sigma = 0.0035;  ///< rad, of map and sensor together, about each axis normal to down (> 0)
  bool has_heading = false;
  /// Measured orientation of the camera in the world (only its rotation about down is used), with has_heading.
  Eigen::Matrix3d R_world_cam = Eigen::Matrix3d::Identity();
  double heading_sigma = 0.0;  ///< rad, about down, with has_heading (> 0)
};

/// The IMU's attitude at an image's stamp and the rotation of the camera frame from the IMU frame (the mounts).
struct ImuAttitude
{
  Eigen::Quaterniond q_G_imu = Eigen::Quaterniond::Identity();  ///< orientation of imu in G at the image's stamp
  Eigen::Matrix3d R_cam_imu = Eigen::Matrix3d::Identity();      ///< rotation camera <- imu
};

struct AttitudeAidingParams
{
  double tilt_sigma = 0.0035;     ///< rad: the IMU's roll/pitch error, about each axis normal to down
  double heading_noise = 0.0035;  ///< rad: the IMU's yaw error from one sample to the next (its short-term noise)
  /// rad/sqrt(s): how fast the tie between the IMU's yaw and the world's loses trust (the IMU's yaw drift, taken as a
  /// random walk; 1e-3 covers a drift of 1 deg/min over gaps of 10 s)
  double heading_random_walk = 1e-3;
  /// rad: a pose ties the heading (first time, or again after the tie was lost) only when its rotation about down is
  /// known at least this well
  double heading_tie_sigma = 0.0087;
  double heading_max_sigma = 0.035;  ///< rad: a tie less certain than this is not used (until a pose renews it)
  double heading_gate_chi2 = 16.0;   ///< a pose whose heading disagrees with the tie beyond this does not update it
  int heading_max_rejections = 5;    ///< ... and after this many such poses in a row the tie is dropped
};

/**
 * @brief Turns the IMU's attitude into the fused localiser's AttitudePrior for each image, and keeps the tie between
 * the IMU's yaw (arbitrary, drifting) and the world's: a one-state Kalman filter on the angle about down between the
 * IMU's gravity frame G and the world frame, renewed by every published pose (its rotation about down, with its
 * covariance) and losing trust as a random walk in between. Gravity's direction in the world is the map's. Not
 * thread-safe.
 */
class AttitudeAiding
{
public:
  explicit AttitudeAiding(const AttitudeAidingParams& params = {}) : params_(params) {}

  /// The prior for an image at `stamp`; down_world and map_sigma (rad) are the map's gravity. Nothing when an input is
  /// not finite.
  std::optional<AttitudePrior> prior(double stamp, const ImuAttitude& imu, const Eigen::Vector3d& down_world,
                                     double map_sigma) const;

  /**
   * @brief A published pose renews the heading tie: R_world_cam and the covariance of its rotation (world axes, rad^2,
   * the pose covariance's lower right block). heading_used: that pose already used this tie's heading (its heading is
   * then the filter's update itself, not a new measurement).
   */
  void update(double stamp, const ImuAttitude& imu, const Eigen::Vector3d& down_world,
              const Eigen::Matrix3d& R_world_cam, const Eigen::Matrix3d& rotation_covariance, bool heading_used);

  void reset()
  {
    tied_ = false;
    rejections_ = 0;
  }
  bool tied() const
  {
    return tied_;
  }
  /// The tie's standard deviation at `stamp`, rad (infinity when there is none).
  double headingSigma(double stamp) const;

private:
  /// Rotation G -> world for the offset psi about up: Rot(up, psi) * A, with A taking G's z to the world's up.
  static Eigen::Matrix3d worldFromG(const Eigen::Vector3d& down_world, double psi);
  /// The offset psi that R_world_cam and the IMU's attitude imply.
  static double offsetOf(const ImuAttitude& imu, const Eigen::Vector3d& down_world, const Eigen::Matrix3d& R_world_cam);

  AttitudeAidingParams params_;
  bool tied_ = false;
  double psi_ = 0.0, var_ = 0.0, stamp_ = 0.0;
  int rejections_ = 0;
};

/// Unit down vector in the imu frame from the orientation of imu in G: R_G_imu^T * (0, 0, -1).
Eigen::Vector3d downInImu(const Eigen::Quaterniond& q_G_imu);

/**
 * @brief Readings in time order, the one mechanism of AttitudeBuffer and ScalarBuffer: kept for `history` seconds
 * behind the newest; at(stamp) interpolates (`interpolate(a, b, f)`, f in [0, 1]) between the two readings around a
 * stamp when they are at most `max_gap` apart, and takes the newest or oldest as it is within `max_gap` / 2 of it.
 */
template <class T>
class TimedSeries
{
public:
  TimedSeries(double history, double max_gap) : history_(history), max_gap_(max_gap) {}

  /// Refused (false) when the stamp is not finite or not newer than the newest reading's.
  bool add(double stamp, const T& value)
  {
    if (!std::isfinite(stamp) || (!samples_.empty() && !(stamp > samples_.back().first)))
    {
      return false;
    }
    samples_.emplace_back(stamp, value);
    while (samples_.size() > 1 && samples_.front().first < stamp - history_)
    {
      samples_.pop_front();
    }
    return true;
  }

  template <class Interpolate>
  std::optional<T> at(double stamp, Interpolate interpolate) const
  {
    if (samples_.empty() || !std::isfinite(stamp))
    {
      return std::nullopt;
    }
    const double reach = 0.5 * max_gap_;
    if (stamp >= samples_.back().first)
    {
      return stamp - samples_.back().first <= reach ? std::optional<T>(samples_.back().second) : std::nullopt;
    }
    if (stamp <= samples_.front().first)
    {
      return samples_.front().first - stamp <= reach ? std::optional<T>(samples_.front().second) : std::nullopt;
    }
    // first reading newer than stamp; its predecessor is at or before it
    const auto after = std::upper_bound(samples_.begin(), samples_.end(), stamp,
                                        [](double s, const std::pair<double, T>& a) { return s < a.first; });
    const auto before = after - 1;
    const double gap = after->first - before->first;
    if (gap > max_gap_)
    {
      return std::nullopt;
    }
    return interpolate(before->second, after->second, (stamp - before->first) / gap);
  }

  std::optional<double> newestStamp() const
  {
    return samples_.empty() ? std::nullopt : std::optional<double>(samples_.back().first);
  }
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
  std::deque<std::pair<double, T>> samples_;  ///< (stamp, value)
};

/**
 * @brief Attitudes in time order, kept for `history` seconds behind the newest; interpolated (slerp) at any stamp that
 * lies between two samples at most `max_gap` apart, or within `max_gap` / 2 of the newest or oldest sample (taken as
 * it is). Not thread-safe.
 */
class AttitudeBuffer
{
public:
  explicit AttitudeBuffer(double history = 2.0, double max_gap = 0.1) : series_(history, max_gap) {}

  /// Adds a sample. Refused (false, nothing stored) when the orientation is not finite or far from unit (|q| outside
  /// 0.9..1.1) or the stamp is not newer than the newest sample's (out of order or repeated).
  bool add(const AttitudeSample& sample);

  /// q_G_imu at `stamp`, or nothing when no sample is close enough (see the class comment).
  std::optional<Eigen::Quaterniond> attitudeAt(double stamp) const;

  /// downInImu(attitudeAt(stamp)).
  std::optional<Eigen::Vector3d> downAt(double stamp) const;

  /// Stamp of the newest sample; nothing when empty.
  std::optional<double> newestStamp() const
  {
    return series_.newestStamp();
  }
  void clear()
  {
    series_.clear();
  }
  std::size_t size() const
  {
    return series_.size();
  }

private:
  TimedSeries<Eigen::Quaterniond> series_;  ///< q_G_imu, normalised
};

/// Standard gravity, m/s^2 (the pressure-to-depth conversion).
constexpr double kStandardGravity = 9.80665;

/// The height of a water column of `pascal` Pa (a pressure difference, or a pressure's sigma): pascal / (density * g),
/// metres; density in kg/m^3 (> 0).
inline double waterColumn(double pascal, double density)
{
  return pascal / (density * kStandardGravity);
}

/**
 * @brief Depth below the water surface of a pressure sensor: (pressure - surface_pressure) / (density * g), metres
 * (positive down). pressure and surface_pressure in Pa, density in kg/m^3 (> 0).
 */
inline double depthFromPressure(double pressure, double surface_pressure, double density)
{
  return waterColumn(pressure - surface_pressure, density);
}

/**
 * @brief Scalar readings in time order (e.g. a pressure sensor's), with the semantics of AttitudeBuffer: kept for
 * `history` seconds behind the newest, interpolated linearly between two readings at most `max_gap` apart, or taken
 * as they are within `max_gap` / 2 of the newest or oldest. Not thread-safe.
 */
class ScalarBuffer
{
public:
  explicit ScalarBuffer(double history = 2.0, double max_gap = 0.2) : series_(history, max_gap) {}

  /// Adds a reading; refused (false) when the value or stamp is not finite or the stamp not newer than the newest.
  bool add(double stamp, double value);

  /// The value at `stamp`, or nothing when no reading is close enough.
  std::optional<double> valueAt(double stamp) const;

  /// Stamp of the newest reading; nothing when empty.
  std::optional<double> newestStamp() const
  {
    return series_.newestStamp();
  }
  void clear()
  {
    series_.clear();
  }
  std::size_t size() const
  {
    return series_.size();
  }

private:
  TimedSeries<double> series_;
};

}  // namespace tagloc
