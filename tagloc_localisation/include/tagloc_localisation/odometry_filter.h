/**
 * @file odometry_filter.h
 * @brief The vehicle's continuous pose between and through images (ROS-free): an error-state Kalman filter driven by
 * the IMU's angular velocity and specific force, corrected by each image's pose (fused_pose.h, with its covariance)
 * and by the pressure sensor's depth, each gated.
 *
 * Frames: world = the map's world frame, imu = the IMU's frame (rigidly mounted on base by T_base_imu), base = the
 * vehicle body frame. T_a_b is the pose of b in a. Lengths in metres, angles in radians, times in seconds.
 *
 * State: position p and velocity v of imu's origin in world, orientation R = R_world_imu, gyro bias b_g and
 * accelerometer bias b_a (imu axes), and the depth offset d0 (the depth the pressure sensor would read at the world's
 * origin: the map's reference tag depth, sensor offset included). The error state (16) is [dp, dv, dtheta, db_g, db_a,
 * dd0] with p = p^ + dp (world axes), R = R^ Exp(dtheta) (imu axes) and the rest additive. Prediction integrates the
 * IMU's readings (bias removed, gravity g * down_world added) between samples; the covariance grows with the readings'
 * noise densities and the biases' random walks.
 *
 * Time: readings and measurements may arrive out of order within `max_delay` (an image's pose comes after the IMU has
 * run past its stamp): the filter keeps a settled state `max_delay` behind the newest event and the events after
 * it, and replays them in stamp order when an older event arrives. A measurement older than the settled state is
 * dropped (counted).
 *
 * Trust: the filter starts at the first pose (velocity 0 with initial_velocity_sigma), and stops (nothing published
 * until the next pose starts it again) when the IMU's readings are further apart than max_imu_gap, when no pose was
 * accepted for max_dead_reckoning seconds, when a reading reaches max_angular_rate or max_acceleration (the sensor's
 * full scale: saturated, or a glitch), when its position's standard deviation along any axis exceeds
 * max_position_sigma. After max_rejections poses in a row refused by the gate the last one restarts it where it is
 * (position and orientation; the velocity from the last two refused poses, with initial_velocity_sigma; the biases
 * kept when plausible). A start after a stop keeps what the filter had estimated of its sensors: the biases, when
 * plausible, their covariance grown by their random walks since its last accepted pose, and the depth offset, its
 * variance grown by its random walk while stopped, unless it is more than 3 sigma from the map's reference depth (a
 * property of the sensor and the weather, not of the motion). The first start takes zero biases (their priors
 * gyro_bias_sigma, accel_bias_sigma) and the map's reference depth with its sigma and depth_offset_sigma, or without
 * one the first depth. A second pose from restart_tags tags or more (an image of several tags has no mirrored twin)
 * that the gate refuses with no pose accepted since the first restarts its position, orientation and velocity: the
 * filter forgets them (and their correlations; the velocity keeps its value with initial_velocity_sigma), keeps the
 * biases and the depth offset, and the pose updates it. The images decide; the filter's past does not outvote them.
 */
#pragma once

#include <Eigen/Geometry>
#include <deque>
#include <optional>

#include "tagloc_localisation/se3.h"

namespace tagloc
{
/// One reading of the IMU's rate gyro and accelerometer.
struct InertialReading
{
  double stamp = 0.0;                                             ///< s
  Eigen::Vector3d angular_velocity = Eigen::Vector3d::Zero();     ///< rad/s, imu axes
  Eigen::Vector3d linear_acceleration = Eigen::Vector3d::Zero();  ///< specific force, m/s^2, imu axes (+g up at rest)
  /// Unit down in imu axes from the IMU's attitude, when it has one (only used to find the world's down when the map
  /// has no gravity).
  std::optional<Eigen::Vector3d> down_imu;
};

struct OdometryFilterParams
{
  // defaults: a consumer MEMS IMU's datasheet (300 ug/sqrt(Hz), 0.011 deg/s/sqrt(Hz))
  double gyro_noise = 2e-4;                ///< rad/s/sqrt(Hz): the gyro's white noise density
  double accel_noise = 3e-3;               ///< m/s^2/sqrt(Hz): the accelerometer's
  double gyro_bias_random_walk = 5e-5;     ///< rad/s/sqrt(s)
  double accel_bias_random_walk = 5e-4;    ///< m/s^2/sqrt(s)
  double gyro_bias_sigma = 0.01;           ///< rad/s: the gyro bias before any pose (per axis)
  double accel_bias_sigma = 0.1;           ///< m/s^2: the accelerometer bias before any pose (per axis)
  double initial_velocity_sigma = 0.5;     ///< m/s: the velocity when the filter starts (per axis)
  double depth_offset_random_walk = 1e-3;  ///< m/sqrt(s): drift of the pressure sensor's offset (weather, tide)
  /// m: the depth reading's offset against the map's reference depth when the filter first starts, on top of the
  /// map's own sigma (the sensor's bias, the surface pressure's change since the registration); the poses refine it
  double depth_offset_sigma = 0.05;
  double gravity = 9.80665;          ///< m/s^2: the magnitude of gravity
  double pose_gate_chi2 = 22.5;      ///< 6 dof: a pose further from the prediction is refused (p = 0.001)
  double depth_gate_chi2 = 16.0;     ///< 1 dof: a depth further from the prediction is refused
  int max_rejections = 10;           ///< poses refused in a row after which the last one restarts the filter
  int restart_tags = 2;              ///< two refused poses of this many tags, none accepted between, restart it
  double max_dead_reckoning = 10.0;  ///< s without an accepted pose after which the filter stops
  double max_position_sigma = 0.5;   ///< m: a position less certain than this (any axis) stops the filter
  double max_imu_gap = 0.1;          ///< s: readings further apart than this stop the filter
  /// rad/s and m/s^2: a reading at either is at a consumer MEMS IMU's full scale (2000 deg/s, 16 g): saturated, or a
  /// glitch; the prediction cannot follow it, and the filter stops (until the next pose)
  double max_angular_rate = 34.9;
  double max_acceleration = 156.9;
  double max_delay = 0.5;  ///< s: how late (behind the newest reading) a measurement may arrive
};

/// The filter's estimate at one instant, for base (the vehicle), in the conventions of ~pose and nav_msgs/Odometry.
struct OdometryEstimate
{
  double stamp = 0.0;
  Eigen::Isometry3d T_world_base = Eigen::Isometry3d::Identity();
  /// [dp, dtheta] of base in world: position world axes, rotation about the world's fixed axes (fused_pose.h)
  Matrix6d pose_covariance = Matrix6d::Zero();
  Eigen::Vector3d linear_velocity = Eigen::Vector3d::Zero();   ///< of base's origin, m/s, base axes
  Eigen::Vector3d angular_velocity = Eigen::Vector3d::Zero();  ///< rad/s, base axes
  Matrix6d twist_covariance = Matrix6d::Zero();                ///< [linear, angular], base axes
  double since_pose = 0.0;  ///< s since the last accepted pose (dead reckoning when > an image period)
  /// m: the depth offset (what the pressure sensor would read at the world's origin) and its sigma; sigma -1 while
  /// the filter has none (no reference depth and no depth yet)
  double depth_offset = 0.0, depth_offset_sigma = -1.0;
};

/// What became of a measurement.
enum class OdometryUpdate
{
  kAccepted,
  kStarted,   ///< a pose started (or restarted) the filter
  kRejected,  ///< outside the gate
  kIgnored,   ///< a depth before the filter runs, or an input that is not finite
  kTooLate,   ///< older than the settled state (more than max_delay behind the newest reading)
};

/// Running counts, for diagnostics.
struct OdometryCounters
{
  unsigned long readings = 0, poses_accepted = 0, poses_rejected = 0, depths_accepted = 0, depths_rejected = 0,
                too_late = 0, starts = 0, stops_imu_gap = 0, stops_imu_range = 0, stops_dead_reckoning = 0,
                stops_uncertain = 0, restarts_rejected = 0;
};

/**
 * @brief What ~pose gives for an image while the odometry runs (the nodelet's pose_from_odometry): the filter's
 * estimate at the image's stamp (at_stamp of addPose) when it took the image's pose (accepted, or restarted at it);
 * its prediction when the gate refused the pose and the prediction knows the position better than the image (the
 * trace of the position covariance: a filter that just started, or that dead-reckoned through a fast move, does
 * not); nothing otherwise (the image's own estimate).
 */
std::optional<OdometryEstimate> poseFromOdometry(OdometryUpdate outcome,
                                                 const std::optional<OdometryEstimate>& at_stamp,
                                                 const Matrix6d& image_covariance);

/**
 * @brief What ~pose gives for an image that has no pose of its own while the odometry runs (its map tags were missed,
 * e.g. blurred by a fast turn, or its pose was refused as ambiguous): the filter's prediction at the image's stamp
 * (OdometryFilter::estimateAt) when that prediction puts at least one map tag wholly in the image (`tags_in_view`,
 * mapTagsInView of tag_tracker.h: the image should have given a pose) and knows the position to `max_sigma` (m: the
 * largest standard deviation of its position, along any direction); nothing otherwise, and nothing when max_sigma is
 * not positive.
 */
std::optional<OdometryEstimate> poseWithoutImagePose(const std::optional<OdometryEstimate>& prediction,
                                                     int tags_in_view, double max_sigma);

/**
 * @brief The error-state Kalman filter of the file comment. Not thread-safe.
 */
class OdometryFilter
{
public:
  using Vector16d = Eigen::Matrix<double, 16, 1>;
  using Matrix16d = Eigen::Matrix<double, 16, 16>;

  explicit OdometryFilter(const OdometryFilterParams& params = {});

  /// The IMU's mount (base <- imu); a different one restarts the filter.
  void setImuMount(const Eigen::Isometry3d& T_base_imu);
  /// The pressure sensor's position in base (default its origin), for the depths that follow.
  void setPressureSensor(const Eigen::Vector3d& pressure_in_base)
  {
    pressure_in_base_ = pressure_in_base;
  }
  /// The world's down (unit, the map's gravity); without it the filter takes it from the IMU's attitude and the first
  /// pose.
  void setGravity(const std::optional<Eigen::Vector3d>& down_world);
  /// The map's reference tag depth (m, positive down) and its sigma; without it the first depth sets the offset.
  void setReferenceDepth(const std::optional<double>& depth, double sigma);
  /// Forgets everything (e.g. a new map); the next pose starts the filter.
  void reset();

  /// An IMU reading; false (ignored) when not finite or not newer than the newest.
  bool addReading(const InertialReading& reading);
  /**
   * @brief An image's pose of base in world with its covariance (fused_pose.h convention). With `at_stamp`: the
   * filter's estimate at the pose's stamp right after it, while the filter runs: the image, the IMU and the depths
   * before it together when the pose was accepted (or the pose itself when it started the filter), the prediction of
   * the IMU and the depths alone when the gate refused it; nothing when the filter does not run. `tags`: how many tags
   * the pose is from (restart_tags).
   */
  OdometryUpdate addPose(double stamp, const Eigen::Isometry3d& T_world_base, const Matrix6d& covariance,
                         std::optional<OdometryEstimate>* at_stamp = nullptr, int tags = 1);
  /// The pressure sensor's depth (m, positive down) and its sigma (m).
  OdometryUpdate addDepth(double stamp, double depth, double sigma);

  /// The estimate at the newest event, when the filter runs.
  std::optional<OdometryEstimate> estimate() const;
  /**
   * @brief The filter's prediction at `stamp` without changing it (an image that gave no pose): the state after the
   * last event at or before the stamp, carried to it by that event's reading; nothing when the filter does not run
   * there, when the stamp is older than the settled state (max_delay behind the newest event) or more than
   * max_imu_gap after the last reading before it.
   */
  std::optional<OdometryEstimate> estimateAt(double stamp) const;
  bool running() const
  {
    return current_.running;
  }
  const OdometryCounters& counters() const
  {
    return counters_;
  }

private:
  struct State
  {
    bool running = false;
    bool has_reading = false;
    double stamp = 0.0;
    double reading_dt = 0.01;    ///< s between the last two readings
    double reading_stamp = 0.0;  ///< s, the last reading's stamp (stamp may be a later measurement's)
    Eigen::Vector3d omega = Eigen::Vector3d::Zero(), accel = Eigen::Vector3d::Zero();  ///< the last reading
    /// the reading before the last (with it, each step's second difference: the integration's own error)
    bool has_before = false;
    Eigen::Vector3d omega_before = Eigen::Vector3d::Zero(), accel_before = Eigen::Vector3d::Zero();
    std::optional<Eigen::Vector3d> down_imu;
    Eigen::Vector3d p = Eigen::Vector3d::Zero(), v = Eigen::Vector3d::Zero();
    Eigen::Matrix3d R = Eigen::Matrix3d::Identity();
    Eigen::Vector3d b_g = Eigen::Vector3d::Zero(), b_a = Eigen::Vector3d::Zero();
    double d0 = 0.0;
    bool has_depth_offset = false;
    double stopped_stamp = 0.0;  ///< when the filter last stopped
    Matrix16d P = Matrix16d::Zero();
    double last_pose = 0.0;
    bool biases_estimated = false;  ///< a pose was accepted since the first start: b_g, b_a and their P are the IMU's
    int rejections = 0;
    int several_rejections = 0;  ///< refused poses of restart_tags tags or more since the last accepted one
    bool has_refused = false;    ///< the last pose was refused: its stamp and position
    double refused_stamp = 0.0;
    Eigen::Vector3d refused_position = Eigen::Vector3d::Zero();
    std::optional<Eigen::Vector3d> down_world;  ///< the map's, or found at the start
  };
  enum class Kind
  {
    kReading,
    kPose,
    kDepth
  };
  struct Event
  {
    Kind kind = Kind::kReading;
    double stamp = 0.0;
    InertialReading reading;
    Eigen::Isometry3d T_world_base = Eigen::Isometry3d::Identity();
    Matrix6d covariance = Matrix6d::Zero();
    int tags = 1;
    double depth = 0.0, depth_sigma = 0.0;
  };

  /// Inserts an event in stamp order and brings current_ up to date, replaying the events after it from the state
  /// before it; the outcome of the event, and with `after` the estimate right after it.
  OdometryUpdate add(const Event& event, std::optional<OdometryEstimate>* after = nullptr);
  std::optional<OdometryEstimate> estimateOf(const State& s) const;
  /// Applies one event to a state; counts only when `count`.
  OdometryUpdate apply(const Event& event, State* s, bool count);
  /// Carries s to `to` on its reading (for a whole step: the integral of the parabola through the last three readings,
  /// over the step, divided by dt); `coning`: the rotation vector's
  /// second-order term of the step, dt^2/12 (w_a x w_b) for its readings w_a, w_b (imu axes, biases removed);
  /// `d2_omega`, `d2_accel`: the readings' second difference (imu axes), whose dt/12 is the step's own integration
  /// error, added to the covariance. All zero for a part of a step (a measurement between two readings).
  void propagate(State* s, double to, const Eigen::Vector3d& coning = Eigen::Vector3d::Zero(),
                 const Eigen::Vector3d& d2_omega = Eigen::Vector3d::Zero(),
                 const Eigen::Vector3d& d2_accel = Eigen::Vector3d::Zero()) const;
  OdometryUpdate updatePose(const Event& e, State* s, bool count);
  /// A pose the gate refused: counted, and the max_rejections-th in a row restarts the filter at it.
  OdometryUpdate refusePose(const Event& e, State* s, bool count);
  OdometryUpdate updateDepth(const Event& e, State* s, bool count);
  void start(const Event& e, State* s, bool keep_motion) const;
  void stop(State* s, unsigned long* counter, bool count);

  OdometryFilterParams params_;
  Eigen::Isometry3d T_base_imu_ = Eigen::Isometry3d::Identity();
  Eigen::Vector3d pressure_in_base_ = Eigen::Vector3d::Zero();
  std::optional<Eigen::Vector3d> map_down_;
  std::optional<double> reference_depth_;
  double reference_depth_sigma_ = 0.0;

  State settled_;  ///< the state after every event older than the newest reading minus max_delay
  struct Pending
  {
    Event event;
    State after;  ///< the state once this event and those before it are applied
  };
  std::deque<Pending> events_;  ///< the events after settled_, in stamp order
  /// The first pending event stamped after `stamp` (events of that stamp come before it).
  std::deque<Pending>::const_iterator firstAfter(double stamp) const;
  State current_;  ///< settled_ with events_ applied (the last one's `after`)
  double newest_reading_ = -1e300;
  double newest_event_ = -1e300;  ///< newest stamp of any event
  OdometryCounters counters_;
};

}  // namespace tagloc
