#include "tagloc_localisation/localisation_params.h"

#include "tagloc_localisation/attitude.h"

namespace tagloc
{
namespace
{
/// Collects the errors; the value is written as the old nodelet wrote it (std::to_string for numbers).
class Checker
{
public:
  explicit Checker(std::vector<ParameterError>* errors) : errors_(errors) {}
  void fail(const std::string& name, const std::string& value, const std::string& why)
  {
    errors_->push_back({name, value, why});
  }
  template <class T>
  void require(bool ok, const std::string& name, T value, const std::string& why)
  {
    if (!ok)
    {
      fail(name, std::to_string(value), why);
    }
  }
  void positive(const std::string& name, double value)
  {
    require(value > 0.0, name, value, "must be > 0");
  }
  void nonNegative(const std::string& name, double value)
  {
    require(value >= 0.0, name, value, "must be >= 0 (0 disables)");
  }

private:
  std::vector<ParameterError>* errors_;
};

void checkFrames(const LocalisationParams& p, Checker* c)
{
  for (const auto& [name, value] : {std::pair<const char*, const std::string*>{"world_frame", &p.world_frame},
                                    {"base_frame", &p.base_frame},
                                    {"camera_frame", &p.camera_frame}})
  {
    if (value->empty())
    {
      c->fail(name, "''", "must name a frame");
    }
  }
  if (!p.odom_frame.empty() && (p.odom_frame == p.world_frame || p.odom_frame == p.base_frame))
  {
    c->fail("odom_frame", p.odom_frame, "must differ from world_frame and base_frame (empty = no odom frame)");
  }
  c->require(p.tag_size > 0.0, "tag_size", p.tag_size, "must be > 0 (metres)");
  c->require(p.queue_size >= 1, "queue_size", p.queue_size, "must be >= 1");
  c->require(p.path_max_length >= 0, "path_max_length", p.path_max_length, "must be >= 0 (0 = unbounded)");
  c->require(p.path_publish_rate > 0.0, "path_publish_rate", p.path_publish_rate, "must be > 0 (Hz)");
}

void checkDetector(const DetectorParams& d, Checker* c)
{
  if (familyMaxId(d.family) < 0)
  {
    std::string known;
    for (const auto& f : knownFamilies())
    {
      known += (known.empty() ? "" : ", ") + f;
    }
    c->fail("tag_family", d.family, "unknown family (known: " + known + ")");
  }
  c->require(d.quad_decimate >= 1.0, "quad_decimate", d.quad_decimate, "must be >= 1");
  c->require(d.quad_sigma >= 0.0, "quad_sigma", d.quad_sigma, "must be >= 0 (pixels)");
  c->require(d.nthreads >= 1, "nthreads", d.nthreads, "must be >= 1");
  c->require(d.max_hamming >= 0 && d.max_hamming <= 3, "max_hamming", d.max_hamming, "must be 0..3");
}

void checkTracker(const TagTrackerParams& tr, Checker* c)
{
  c->require(tr.full_frame_every >= 0, "tracking_full_frame_every", tr.full_frame_every,
             "must be >= 0 (0 = by time only)");
  c->require(tr.search_period >= 0.0, "tracking_search_period", tr.search_period, "must be >= 0 (s, 0 = frames only)");
  c->require(tr.small_tag_px >= 0.0, "tracking_small_tag", tr.small_tag_px,
             "must be >= 0 (pixels, 0 = never full resolution)");
  c->require(tr.window_quad_decimate >= 1.0, "tracking_quad_decimate", tr.window_quad_decimate, "must be >= 1");
  c->require(tr.margin_fraction >= 0.0, "tracking_margin", tr.margin_fraction, "must be >= 0");
  c->require(tr.min_margin_px >= 0.0, "tracking_min_margin", tr.min_margin_px, "must be >= 0 (pixels)");
  c->require(tr.max_prediction_age > 0.0, "tracking_max_age", tr.max_prediction_age, "must be > 0 (s)");
  c->require(tr.acquisition_quad_decimate == 0.0 || tr.acquisition_quad_decimate >= 1.0,
             "tracking_acquisition_decimate", tr.acquisition_quad_decimate, "must be 0 (= quad_decimate) or >= 1");
}

void checkLocaliser(const LocalisationParams& p, Checker* c)
{
  Estimator estimator = Estimator::kFused;
  if (!parseEstimator(p.estimator, &estimator))
  {
    c->fail("estimator", p.estimator, "must be 'fused' or 'best_tag'");
  }
  const LocaliserParams& l = p.localiser;
  c->nonNegative("corner_sigma", l.corner_sigma_px);
  c->nonNegative("min_decision_margin", l.min_decision_margin);
  c->nonNegative("max_tag_reprojection_error", l.max_tag_reprojection_px);
  c->nonNegative("max_distance", l.max_distance);
  c->nonNegative("max_viewing_angle", l.max_viewing_angle);
  c->nonNegative("min_border_distance", l.min_border_distance_px);
  c->positive("outlier_threshold", l.outlier_threshold_px);
  c->positive("hypothesis_gate", l.hypothesis_gate_px);
  c->positive("hypothesis_chi2", l.hypothesis_chi2);
  c->require(l.tag_noise_test >= 0.0 && l.tag_noise_test < 1.0, "tag_noise_test", l.tag_noise_test,
             "must be 0 (off) or a probability below 1");
  c->nonNegative("prior_max_age", l.prior_max_age);
  c->positive("prior_translation_sigma", l.prior_translation_sigma);
  c->positive("prior_rotation_sigma", l.prior_rotation_sigma);
  c->positive("decisive_chi2", l.decisive_chi2);
  c->positive("evidence_time", l.evidence_time);
  c->positive("eq6_distance_scale", l.weights.distance_scale);
  c->positive("eq6_angle_scale", l.weights.angle_scale);
  c->require(l.max_alternative_probability >= 0.0 && l.max_alternative_probability <= 1.0,
             "max_alternative_probability", l.max_alternative_probability, "must be 0..1 (1 = never refused)");
  c->positive("motion_acceleration_noise", l.motion.acceleration_noise);
  c->positive("motion_angular_acceleration_noise", l.motion.angular_acceleration_noise);
  c->positive("motion_gate", l.motion.gate_chi2);
  c->positive("motion_max_gap", l.motion.max_gap);
  c->require(l.max_iterations >= 1, "max_iterations", l.max_iterations, "must be >= 1");
  c->require(l.max_hypotheses >= 1, "max_hypotheses", l.max_hypotheses, "must be >= 1");
  c->positive("imu_max_gap", p.imu_max_gap);
  c->positive("imu_attitude_sigma", p.aiding.tilt_sigma);
  c->positive("imu_heading_noise", p.aiding.heading_noise);
  c->nonNegative("imu_heading_random_walk", p.aiding.heading_random_walk);
  c->positive("heading_tie_sigma", p.aiding.heading_tie_sigma);
  c->nonNegative("heading_max_sigma", p.aiding.heading_max_sigma);
  c->positive("attitude_gate", l.attitude_gate_chi2);
  const OdometryFilterParams& o = p.odometry_filter;
  c->nonNegative("predicted_pose_max_sigma", p.predicted_pose_max_sigma);
  c->positive("gyro_noise", o.gyro_noise);
  c->positive("accel_noise", o.accel_noise);
  c->nonNegative("gyro_bias_random_walk", o.gyro_bias_random_walk);
  c->nonNegative("accel_bias_random_walk", o.accel_bias_random_walk);
  c->positive("gyro_bias_sigma", o.gyro_bias_sigma);
  c->positive("accel_bias_sigma", o.accel_bias_sigma);
  c->positive("odometry_velocity_sigma", o.initial_velocity_sigma);
  c->positive("odometry_pose_gate", o.pose_gate_chi2);
  c->require(o.max_rejections >= 1, "odometry_max_rejections", o.max_rejections, "must be >= 1");
  c->require(o.restart_tags >= 0, "odometry_restart_tags", o.restart_tags, "must be >= 0");
  c->positive("odometry_max_dead_reckoning", o.max_dead_reckoning);
  c->positive("odometry_max_position_sigma", o.max_position_sigma);
  c->nonNegative("odometry_max_delay", o.max_delay);
  c->positive("imu_max_angular_rate", o.max_angular_rate);
  c->positive("imu_max_acceleration", o.max_acceleration);
  c->positive("water_density", p.water_density);
  c->nonNegative("surface_pressure", p.surface_pressure);
  c->positive("pressure_sigma", p.pressure_sigma);
  c->nonNegative("pressure_offset_sigma", p.pressure_offset_sigma);
  c->positive("pressure_gate", o.depth_gate_chi2);
  c->nonNegative("depth_offset_random_walk", o.depth_offset_random_walk);
  c->require(p.diagnostics_min_rate >= 0.0, "diagnostics_min_rate", p.diagnostics_min_rate, "must be >= 0 (Hz)");
}
}  // namespace

std::vector<ParameterError> checkParameters(const LocalisationParams& p)
{
  std::vector<ParameterError> errors;
  Checker checker(&errors);
  checkFrames(p, &checker);
  checkDetector(p.detector, &checker);
  checkTracker(p.tracker, &checker);
  checkLocaliser(p, &checker);
  return errors;
}

void finalise(LocalisationParams* p)
{
  parseEstimator(p->estimator, &p->localiser.estimator);
  p->odometry_filter.max_imu_gap = p->imu_max_gap;
  p->odometry_filter.depth_offset_sigma = waterColumn(p->pressure_offset_sigma, p->water_density);
}

}  // namespace tagloc
