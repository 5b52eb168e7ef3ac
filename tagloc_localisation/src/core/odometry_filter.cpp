#include "tagloc_localisation/odometry_filter.h"

#include <Eigen/Cholesky>
#include <Eigen/Eigenvalues>
#include <algorithm>
#include <cmath>

namespace tagloc
{
namespace
{
// Error-state layout.
constexpr int kP = 0, kV = 3, kTh = 6, kBg = 9, kBa = 12, kD = 15;
/// m^2 and rad^2: the variance of a position and orientation the filter forgot (far above any pose's)
constexpr double kForgotten = 1.0;
/// Poses of several tags (restart_tags) refused with no pose accepted between that make the filter forget where it
/// is: one can be an image whose tags are off together (turbid water), a second is the filter that went wrong.
constexpr int kSeveralRefusals = 2;

/// Adds an error-state correction to the nominal state (the file comment's perturbations).
template <class State>
void inject(const Eigen::Matrix<double, 16, 1>& dx, State* s)
{
  s->p += dx.segment<3>(kP);
  s->v += dx.segment<3>(kV);
  s->R = s->R * expRotation(dx.segment<3>(kTh));
  s->b_g += dx.segment<3>(kBg);
  s->b_a += dx.segment<3>(kBa);
  s->d0 += dx(kD);
}

bool finite(const Eigen::Isometry3d& T)
{
  return T.matrix().allFinite();
}
}  // namespace

OdometryFilter::OdometryFilter(const OdometryFilterParams& params) : params_(params) {}

void OdometryFilter::setImuMount(const Eigen::Isometry3d& T_base_imu)
{
  if (!T_base_imu.isApprox(T_base_imu_, 1e-9))
  {
    T_base_imu_ = T_base_imu;
    reset();
  }
}

void OdometryFilter::setGravity(const std::optional<Eigen::Vector3d>& down_world)
{
  map_down_ = down_world ? std::optional<Eigen::Vector3d>(down_world->normalized()) : std::nullopt;
  reset();
}

void OdometryFilter::setReferenceDepth(const std::optional<double>& depth, double sigma)
{
  reference_depth_ = depth;
  reference_depth_sigma_ = sigma;
  reset();
}

void OdometryFilter::reset()
{
  const bool had_reading = current_.has_reading;
  const State last = current_;
  settled_ = State();
  current_ = State();
  events_.clear();
  if (had_reading)
  {
    // keep the last reading so that the next pose can start the filter before the next reading arrives
    settled_.has_reading = current_.has_reading = true;
    settled_.stamp = current_.stamp = last.stamp;
    settled_.omega = current_.omega = last.omega;
    settled_.accel = current_.accel = last.accel;
    settled_.down_imu = current_.down_imu = last.down_imu;
    settled_.reading_stamp = current_.reading_stamp = last.reading_stamp;
  }
}

bool OdometryFilter::addReading(const InertialReading& reading)
{
  if (!std::isfinite(reading.stamp) || !reading.angular_velocity.allFinite() ||
      !reading.linear_acceleration.allFinite() || !(reading.stamp > newest_reading_))
  {
    return false;
  }
  Event e;
  e.kind = Kind::kReading;
  e.stamp = reading.stamp;
  e.reading = reading;
  newest_reading_ = reading.stamp;
  add(e);
  return true;
}

OdometryUpdate OdometryFilter::addPose(double stamp, const Eigen::Isometry3d& T_world_base, const Matrix6d& covariance,
                                       std::optional<OdometryEstimate>* at_stamp, int tags)
{
  if (at_stamp)
  {
    at_stamp->reset();
  }
  if (!std::isfinite(stamp) || !finite(T_world_base) || !covariance.allFinite())
  {
    return OdometryUpdate::kIgnored;
  }
  Event e;
  e.kind = Kind::kPose;
  e.stamp = stamp;
  e.T_world_base = T_world_base;
  e.covariance = 0.5 * (covariance + covariance.transpose());
  e.tags = tags;
  return add(e, at_stamp);
}

OdometryUpdate OdometryFilter::addDepth(double stamp, double depth, double sigma)
{
  if (!std::isfinite(stamp) || !std::isfinite(depth) || !std::isfinite(sigma) || !(sigma > 0.0))
  {
    return OdometryUpdate::kIgnored;
  }
  Event e;
  e.kind = Kind::kDepth;
  e.stamp = stamp;
  e.depth = depth;
  e.depth_sigma = sigma;
  return add(e);
}

OdometryUpdate OdometryFilter::add(const Event& event, std::optional<OdometryEstimate>* after)
{
  if (settled_.has_reading && event.stamp < settled_.stamp)
  {
    ++counters_.too_late;
    return OdometryUpdate::kTooLate;
  }
  // after the events of the same stamp (a reading before a measurement of its stamp keeps its order)
  const auto at = firstAfter(event.stamp);
  const bool last = at == events_.end();
  const auto inserted = events_.insert(at, Pending{event, State()});
  OdometryUpdate outcome = OdometryUpdate::kAccepted;
  if (!last)
  {
    current_ = inserted == events_.begin() ? settled_ : std::prev(inserted)->after;
  }
  for (auto it = inserted; it != events_.end(); ++it)
  {
    const OdometryUpdate o = apply(it->event, &current_, false);
    it->after = current_;
    if (it == inserted)
    {
      outcome = o;
      if (after && current_.running)
      {
        *after = estimateOf(current_);
      }
    }
  }
  // settle what can no longer be overtaken (counted once, here)
  newest_event_ = std::max(newest_event_, event.stamp);
  while (!events_.empty() && events_.front().event.stamp < newest_event_ - params_.max_delay)
  {
    apply(events_.front().event, &settled_, true);
    events_.pop_front();
  }
  return outcome;
}

void OdometryFilter::stop(State* s, unsigned long* counter, bool count)
{
  s->running = false;
  s->stopped_stamp = s->stamp;
  s->rejections = 0;
  s->several_rejections = 0;
  if (count)
  {
    ++*counter;
  }
}

OdometryUpdate OdometryFilter::apply(const Event& e, State* s, bool count)
{
  switch (e.kind)
  {
    case Kind::kReading:
    {
      const InertialReading& r = e.reading;
      if (count)
      {
        ++counters_.readings;
      }
      const Eigen::Vector3d last_omega = s->omega, last_accel = s->accel;
      const bool had_reading = s->has_reading;
      const double last_stamp = s->stamp;
      if (s->running)
      {
        if (r.stamp - s->stamp > params_.max_imu_gap)
        {
          stop(s, &counters_.stops_imu_gap, count);
        }
        else if (r.angular_velocity.norm() > params_.max_angular_rate ||
                 r.linear_acceleration.norm() > params_.max_acceleration)
        {
          stop(s, &counters_.stops_imu_range, count);
        }
        else
        {
          // the mean of the last and this reading over the interval, less a twelfth of the readings' second
          // difference: the integral of the parabola through the last three readings (the trapezoid is exact only
          // for a rate that changes linearly; its error, dt^3/12 times the rate's second derivative). What that
          // leaves is not known: the correction's own size is added as uncertainty (noise-sized for a vehicle's
          // smooth motion, large where the rate turns within a few samples, as in a spin)
          const Eigen::Vector3d d2_omega =
              s->has_before ? Eigen::Vector3d(r.angular_velocity - 2.0 * last_omega + s->omega_before)
                            : Eigen::Vector3d::Zero();
          const Eigen::Vector3d d2_accel =
              s->has_before ? Eigen::Vector3d(r.linear_acceleration - 2.0 * last_accel + s->accel_before)
                            : Eigen::Vector3d::Zero();
          // a rate whose axis turns within the step (coning) turns the vehicle by more than its mean: the rotation
          // vector of a rate linear over the step is the mean's plus dt^2/12 (w_a x w_b), exact to third order (at 30
          // rad/s about axes 60 deg apart, 0.3 deg a step)
          const double dt = r.stamp - last_stamp;
          const Eigen::Vector3d coning = dt * dt / 12.0 * (last_omega - s->b_g).cross(r.angular_velocity - s->b_g);
          s->omega = 0.5 * (last_omega + r.angular_velocity) - d2_omega / 12.0;
          s->accel = 0.5 * (last_accel + r.linear_acceleration) - d2_accel / 12.0;
          propagate(s, r.stamp, coning, d2_omega, d2_accel);
        }
      }
      if (had_reading && r.stamp > s->reading_stamp)
      {
        s->reading_dt = r.stamp - s->reading_stamp;
      }
      s->reading_stamp = r.stamp;
      s->has_before = had_reading;
      s->omega_before = last_omega;
      s->accel_before = last_accel;
      s->has_reading = true;
      s->stamp = r.stamp;
      s->omega = r.angular_velocity;
      s->accel = r.linear_acceleration;
      s->down_imu = r.down_imu;
      if (s->running)
      {
        const Eigen::Vector3d sigma = s->P.block<3, 3>(kP, kP).diagonal().cwiseSqrt();
        if (r.stamp - s->last_pose > params_.max_dead_reckoning)
        {
          stop(s, &counters_.stops_dead_reckoning, count);
        }
        else if (sigma.maxCoeff() > params_.max_position_sigma)
        {
          stop(s, &counters_.stops_uncertain, count);
        }
      }
      return OdometryUpdate::kAccepted;
    }
    case Kind::kPose:
      return updatePose(e, s, count);
    case Kind::kDepth:
      return updateDepth(e, s, count);
  }
  return OdometryUpdate::kIgnored;
}

void OdometryFilter::propagate(State* s, double to, const Eigen::Vector3d& coning, const Eigen::Vector3d& d2_omega,
                               const Eigen::Vector3d& d2_accel) const
{
  const double dt = to - s->stamp;
  if (!(dt > 0.0))
  {
    return;
  }
  const Eigen::Vector3d g = params_.gravity * s->down_world.value_or(-Eigen::Vector3d::UnitZ());
  const Eigen::Vector3d omega = s->omega - s->b_g;
  const Eigen::Vector3d accel = s->accel - s->b_a;
  // the specific force turned by the orientation at the middle of the step (at the start, a turn of 0.3 rad/s
  // over 10 ms tilts gravity's 9.8 m/s^2 by 1.5 mrad: 1.5 cm of error after 2 s)
  const Eigen::Matrix3d R = s->R * expRotation(0.5 * omega * dt);
  const Eigen::Vector3d a_world = R * accel + g;
  s->p += s->v * dt + 0.5 * a_world * dt * dt;
  s->v += a_world * dt;
  s->R = s->R * expRotation(omega * dt + coning);
  s->stamp = to;

  Matrix16d F = Matrix16d::Identity();
  F.block<3, 3>(kP, kV) = Eigen::Matrix3d::Identity() * dt;
  F.block<3, 3>(kV, kTh) = -R * skew(accel) * dt;
  F.block<3, 3>(kV, kBa) = -R * dt;
  F.block<3, 3>(kTh, kTh) = expRotation(-omega * dt);  // (R at the middle above: the same to first order)
  F.block<3, 3>(kTh, kBg) = -Eigen::Matrix3d::Identity() * dt;
  Vector16d q = Vector16d::Zero();
  q.segment<3>(kV).setConstant(params_.accel_noise * params_.accel_noise * dt);
  q.segment<3>(kTh).setConstant(params_.gyro_noise * params_.gyro_noise * dt);
  q.segment<3>(kBg).setConstant(params_.gyro_bias_random_walk * params_.gyro_bias_random_walk * dt);
  q.segment<3>(kBa).setConstant(params_.accel_bias_random_walk * params_.accel_bias_random_walk * dt);
  q(kD) = params_.depth_offset_random_walk * params_.depth_offset_random_walk * dt;
  s->P = F * s->P * F.transpose();
  s->P.diagonal() += q;
  // the step's integration error (rank one each: along the second differences)
  const Eigen::Vector3d e_theta = dt / 12.0 * d2_omega, e_v = dt / 12.0 * (R * d2_accel);
  s->P.block<3, 3>(kTh, kTh) += e_theta * e_theta.transpose();
  s->P.block<3, 3>(kV, kV) += e_v * e_v.transpose();
}

void OdometryFilter::start(const Event& e, State* s, bool keep_motion) const
{
  // a restart after refused poses takes the velocity the last two refused poses give (with its initial sigma), not
  // zero, and keeps the biases when they are plausible (within 3 sigma of their prior): a diverged filter's are not
  Eigen::Vector3d v = Eigen::Vector3d::Zero();
  if (keep_motion && s->has_refused && e.stamp - s->refused_stamp > 1e-3 && e.stamp - s->refused_stamp < 0.5)
  {
    v = (e.T_world_base.translation() - s->refused_position) / (e.stamp - s->refused_stamp);
  }
  const bool plausible = (s->b_g.cwiseAbs().array() < 3.0 * params_.gyro_bias_sigma).all() &&
                         (s->b_a.cwiseAbs().array() < 3.0 * params_.accel_bias_sigma).all();
  // a start after a stop (the IMU saturated or fell silent, no pose for too long) keeps the biases it had estimated:
  // they are the sensor's; their covariance grows by the random walks since the last accepted pose
  const bool keep_biases = plausible && (keep_motion || s->biases_estimated);
  const Eigen::Vector3d b_g = s->b_g, b_a = s->b_a;
  const double since = std::max(0.0, e.stamp - s->last_pose);
  const Eigen::Matrix3d P_bg = s->P.block<3, 3>(kBg, kBg) + Eigen::Matrix3d::Identity() *
                                                                params_.gyro_bias_random_walk *
                                                                params_.gyro_bias_random_walk * since;
  const Eigen::Matrix3d P_ba = s->P.block<3, 3>(kBa, kBa) + Eigen::Matrix3d::Identity() *
                                                                params_.accel_bias_random_walk *
                                                                params_.accel_bias_random_walk * since;
  s->has_refused = false;
  const Eigen::Isometry3d T_world_imu = e.T_world_base * T_base_imu_;
  const Eigen::Vector3d t_ib = invert(T_base_imu_).translation();  // base's origin in imu
  const double depth_var = s->P(kD, kD);
  // the depth offset is the sensor's (and the weather's), not the motion's: kept across a stop, its variance grown
  // by its random walk while the filter was stopped
  const double stopped_for = s->running ? 0.0 : std::max(0.0, e.stamp - s->stopped_stamp);
  const double offset_prior_var =
      reference_depth_sigma_ * reference_depth_sigma_ + params_.depth_offset_sigma * params_.depth_offset_sigma;
  const bool keep_offset = s->has_depth_offset && (!reference_depth_ || std::abs(s->d0 - *reference_depth_) <=
                                                                            3.0 * std::sqrt(offset_prior_var));
  s->running = true;
  s->stamp = e.stamp;
  s->p = T_world_imu.translation();
  s->R = T_world_imu.linear();
  s->v.setZero();
  s->b_g.setZero();
  s->b_a.setZero();
  s->rejections = 0;
  s->several_rejections = 0;
  s->last_pose = e.stamp;
  s->P.setZero();
  // [dp_base, dtheta_world] -> [dp_imu, dtheta_imu]: p = p_base - R t_ib, R = Exp(dtheta_w) R^ -> dtheta = R^T dtheta_w
  Matrix6d M = Matrix6d::Zero();
  M.block<3, 3>(0, 0).setIdentity();
  M.block<3, 3>(0, 3) = s->R * skew(t_ib) * s->R.transpose();
  M.block<3, 3>(3, 3) = s->R.transpose();
  const Matrix6d C = M * e.covariance * M.transpose();
  s->P.block<3, 3>(kP, kP) = C.block<3, 3>(0, 0);
  s->P.block<3, 3>(kP, kTh) = C.block<3, 3>(0, 3);
  s->P.block<3, 3>(kTh, kP) = C.block<3, 3>(3, 0);
  s->P.block<3, 3>(kTh, kTh) = C.block<3, 3>(3, 3);
  s->P.block<3, 3>(kV, kV) = Eigen::Matrix3d::Identity() * std::pow(params_.initial_velocity_sigma, 2);
  s->P.block<3, 3>(kBg, kBg) = Eigen::Matrix3d::Identity() * std::pow(params_.gyro_bias_sigma, 2);
  s->P.block<3, 3>(kBa, kBa) = Eigen::Matrix3d::Identity() * std::pow(params_.accel_bias_sigma, 2);
  s->v = v;  // imu's and base's velocity differ by the turn's lever arm: within initial_velocity_sigma
  if (keep_biases)
  {
    s->b_g = b_g;
    s->b_a = b_a;
    s->P.block<3, 3>(kBg, kBg) = P_bg;
    s->P.block<3, 3>(kBa, kBa) = P_ba;
  }
  if (map_down_)
  {
    s->down_world = map_down_;
  }
  else if (!s->down_world && s->down_imu)
  {
    s->down_world = (s->R * *s->down_imu).normalized();
  }
  if (keep_offset)
  {
    // its marginal variance (the correlations with the motion are gone with it)
    s->P(kD, kD) = depth_var + params_.depth_offset_random_walk * params_.depth_offset_random_walk * stopped_for;
  }
  else if (reference_depth_)
  {
    // the map's reference depth, as sure as the map says and the sensor's offset since (depth_offset_sigma)
    s->d0 = *reference_depth_;
    s->has_depth_offset = true;
    s->P(kD, kD) = std::max(offset_prior_var, 1e-8);
  }
  else
  {
    s->P(kD, kD) = 0.0;  // no offset yet: set by the first depth
  }
}

OdometryUpdate OdometryFilter::updatePose(const Event& e, State* s, bool count)
{
  if (!s->has_reading || std::abs(e.stamp - s->stamp) > params_.max_imu_gap)
  {
    // nothing to predict with: no reading yet, or none for too long (the IMU stopped)
    if (s->running)
    {
      stop(s, &counters_.stops_imu_gap, count);
    }
    return OdometryUpdate::kIgnored;
  }
  if (!s->running)
  {
    start(e, s, false);
    if (count)
    {
      ++counters_.starts;
    }
    return OdometryUpdate::kStarted;
  }
  propagate(s, e.stamp);
  const Eigen::Vector3d t_ib = invert(T_base_imu_).translation();
  const Eigen::Matrix3d R_ib = invert(T_base_imu_).linear();
  const Eigen::Vector3d p_base = s->p + s->R * t_ib;
  const Eigen::Matrix3d R_wb = s->R * R_ib;
  Vector6d r;
  r.head<3>() = e.T_world_base.translation() - p_base;
  r.tail<3>() = logRotation(e.T_world_base.linear() * R_wb.transpose());
  Eigen::Matrix<double, 6, 16> H = Eigen::Matrix<double, 6, 16>::Zero();
  H.block<3, 3>(0, kP).setIdentity();
  H.block<3, 3>(0, kTh) = -s->R * skew(t_ib);
  H.block<3, 3>(3, kTh) = s->R;
  Eigen::LDLT<Matrix6d> ldlt(H * s->P * H.transpose() + e.covariance);
  if (ldlt.info() != Eigen::Success)
  {
    return OdometryUpdate::kIgnored;
  }
  const double chi2 = r.dot(ldlt.solve(r));
  OdometryUpdate outcome = OdometryUpdate::kAccepted;
  if (!(chi2 <= params_.pose_gate_chi2))
  {
    const bool several = params_.restart_tags > 0 && e.tags >= params_.restart_tags;
    if (!several || ++s->several_rejections < kSeveralRefusals)
    {
      return refusePose(e, s, count);
    }
    // the second pose of several tags: the filter forgets where it is and how fast it goes (position, orientation,
    // velocity and their correlations; the velocity back to initial_velocity_sigma about its own value) and keeps
    // the sensors' errors (biases, depth offset); the pose sets the rest, the next ones the velocity
    for (const int b : {kP, kTh, kV})
    {
      s->P.middleRows<3>(b).setZero();
      s->P.middleCols<3>(b).setZero();
      s->P.block<3, 3>(b, b) =
          Eigen::Matrix3d::Identity() * (b == kV ? std::pow(params_.initial_velocity_sigma, 2) : kForgotten);
    }
    ldlt.compute(H * s->P * H.transpose() + e.covariance);
    outcome = OdometryUpdate::kStarted;
    if (count)
    {
      ++counters_.restarts_rejected;
    }
  }
  const Eigen::Matrix<double, 16, 6> K = ldlt.solve(H * s->P).transpose();
  const Vector16d dx = K * r;
  inject(dx, s);
  const Matrix16d IKH = Matrix16d::Identity() - K * H;
  s->P = IKH * s->P * IKH.transpose() + K * e.covariance * K.transpose();
  s->P = 0.5 * (s->P + s->P.transpose());
  s->rejections = 0;
  s->several_rejections = 0;
  s->has_refused = false;
  s->last_pose = e.stamp;
  s->biases_estimated = true;
  if (count && outcome == OdometryUpdate::kAccepted)
  {
    ++counters_.poses_accepted;
  }
  return outcome;
}

OdometryUpdate OdometryFilter::refusePose(const Event& e, State* s, bool count)
{
  if (++s->rejections >= params_.max_rejections)
  {
    start(e, s, true);
    if (count)
    {
      ++counters_.restarts_rejected;
    }
    return OdometryUpdate::kStarted;
  }
  s->has_refused = true;
  s->refused_stamp = e.stamp;
  s->refused_position = e.T_world_base.translation();
  if (count)
  {
    ++counters_.poses_rejected;
  }
  return OdometryUpdate::kRejected;
}

OdometryUpdate OdometryFilter::updateDepth(const Event& e, State* s, bool count)
{
  if (!s->running || !s->down_world || e.stamp - s->stamp > params_.max_imu_gap)
  {
    return OdometryUpdate::kIgnored;
  }
  propagate(s, e.stamp);
  const Eigen::Vector3d& down = *s->down_world;
  const Eigen::Vector3d pressure_in_imu = invert(T_base_imu_) * pressure_in_base_;
  const Eigen::Vector3d sensor = s->p + s->R * pressure_in_imu;
  if (!s->has_depth_offset)
  {
    // the first depth gives the offset: loosely, so that this update sets it and leaves the position alone
    s->d0 = e.depth - down.dot(sensor);
    s->P(kD, kD) = 1.0;
    s->has_depth_offset = true;
  }
  const double r = e.depth - (s->d0 + down.dot(sensor));
  Eigen::Matrix<double, 1, 16> H = Eigen::Matrix<double, 1, 16>::Zero();
  H.block<1, 3>(0, kP) = down.transpose();
  H.block<1, 3>(0, kTh) = -down.transpose() * s->R * skew(pressure_in_imu);
  H(0, kD) = 1.0;
  const double var = e.depth_sigma * e.depth_sigma;
  const double S = (H * s->P * H.transpose())(0, 0) + var;
  if (!(r * r / S <= params_.depth_gate_chi2))
  {
    if (count)
    {
      ++counters_.depths_rejected;
    }
    return OdometryUpdate::kRejected;
  }
  const Vector16d K = s->P * H.transpose() / S;
  const Vector16d dx = K * r;
  inject(dx, s);
  const Matrix16d IKH = Matrix16d::Identity() - K * H;
  s->P = IKH * s->P * IKH.transpose() + var * K * K.transpose();
  s->P = 0.5 * (s->P + s->P.transpose());
  if (count)
  {
    ++counters_.depths_accepted;
  }
  return OdometryUpdate::kAccepted;
}

std::optional<OdometryEstimate> poseFromOdometry(OdometryUpdate outcome,
                                                 const std::optional<OdometryEstimate>& at_stamp,
                                                 const Matrix6d& image_covariance)
{
  if (!at_stamp)
  {
    return std::nullopt;
  }
  if (outcome == OdometryUpdate::kAccepted || outcome == OdometryUpdate::kStarted)
  {
    return at_stamp;
  }
  // refused: the prediction only when it knows the position better than the image does
  if (outcome == OdometryUpdate::kRejected &&
      at_stamp->pose_covariance.topLeftCorner<3, 3>().trace() < image_covariance.topLeftCorner<3, 3>().trace())
  {
    return at_stamp;
  }
  return std::nullopt;
}

std::optional<OdometryEstimate> OdometryFilter::estimate() const
{
  return estimateOf(current_);
}

std::deque<OdometryFilter::Pending>::const_iterator OdometryFilter::firstAfter(double stamp) const
{
  return std::upper_bound(events_.begin(), events_.end(), stamp,
                          [](double t, const Pending& p) { return t < p.event.stamp; });
}

std::optional<OdometryEstimate> OdometryFilter::estimateAt(double stamp) const
{
  if (!std::isfinite(stamp) || (settled_.has_reading && stamp < settled_.stamp))
  {
    return std::nullopt;
  }
  const auto at = firstAfter(stamp);
  State s = at == events_.begin() ? settled_ : std::prev(at)->after;
  if (!s.running || !s.has_reading || stamp - s.stamp > params_.max_imu_gap)
  {
    return std::nullopt;
  }
  propagate(&s, stamp);
  return estimateOf(s);
}

std::optional<OdometryEstimate> poseWithoutImagePose(const std::optional<OdometryEstimate>& prediction,
                                                     int tags_in_view, double max_sigma)
{
  if (!prediction || tags_in_view < 1 || !(max_sigma > 0.0))
  {
    return std::nullopt;
  }
  const Eigen::Matrix3d P = prediction->pose_covariance.topLeftCorner<3, 3>();
  const double largest = Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d>(P, Eigen::EigenvaluesOnly).eigenvalues()(2);
  if (!(largest <= max_sigma * max_sigma))
  {
    return std::nullopt;
  }
  return prediction;
}

std::optional<OdometryEstimate> OdometryFilter::estimateOf(const State& s) const
{
  if (!s.running)
  {
    return std::nullopt;
  }
  OdometryEstimate out;
  out.stamp = s.stamp;
  const Eigen::Isometry3d T_imu_base = invert(T_base_imu_);
  const Eigen::Vector3d t_ib = T_imu_base.translation();
  Eigen::Isometry3d T_world_imu = Eigen::Isometry3d::Identity();
  T_world_imu.linear() = s.R;
  T_world_imu.translation() = s.p;
  out.T_world_base = T_world_imu * T_imu_base;
  // [dp_imu, dtheta_imu] -> [dp_base, dtheta_world]
  Eigen::Matrix<double, 6, 16> J = Eigen::Matrix<double, 6, 16>::Zero();
  J.block<3, 3>(0, kP).setIdentity();
  J.block<3, 3>(0, kTh) = -s.R * skew(t_ib);
  J.block<3, 3>(3, kTh) = s.R;
  out.pose_covariance = J * s.P * J.transpose();
  const Eigen::Vector3d omega = s.omega - s.b_g;  // imu axes
  const Eigen::Matrix3d R_bi = T_base_imu_.linear();
  const Eigen::Matrix3d R_world_base = out.T_world_base.linear();
  out.angular_velocity = R_bi * omega;
  out.linear_velocity = R_world_base.transpose() * (s.v + s.R * omega.cross(t_ib));
  Matrix6d T = Matrix6d::Zero();
  T.block<3, 3>(0, 0) = R_world_base.transpose() * s.P.block<3, 3>(kV, kV) * R_world_base;
  T.block<3, 3>(3, 3) = R_bi * s.P.block<3, 3>(kBg, kBg) * R_bi.transpose() +
                        Eigen::Matrix3d::Identity() * params_.gyro_noise * params_.gyro_noise / s.reading_dt;
  out.twist_covariance = T;
  out.since_pose = s.stamp - s.last_pose;
  if (s.has_depth_offset)
  {
    out.depth_offset = s.d0;
    out.depth_offset_sigma = std::sqrt(std::max(s.P(kD, kD), 0.0));
  }
  return out;
}

}  // namespace tagloc
