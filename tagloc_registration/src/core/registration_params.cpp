#include "tagloc_registration/registration_params.h"

#include <algorithm>
#include <cmath>

#include "tagloc_localisation/text.h"

namespace tagloc
{
std::vector<ParameterError> checkParameters(const RegistrationParams& p)
{
  std::vector<ParameterError> errors;
  const auto fail = [&](const std::string& name, const std::string& value, const std::string& why) {
    errors.push_back({name, value, why});
  };
  const auto num = [](double v) { return std::to_string(v); };

  const int max_id = familyMaxId(p.tag_family);
  if (max_id < 0)
  {
    std::string families;
    for (const auto& f : knownFamilies())
    {
      families += (families.empty() ? "" : ", ") + f;
    }
    fail("tag_family", p.tag_family, "unknown family (known: " + families + ")");
  }
  if (!(p.tag_size > 0.0 && std::isfinite(p.tag_size)))
  {
    fail("tag_size", num(p.tag_size), "must be > 0 (metres, the black border's edge)");
  }
  if (max_id >= 0 && (p.reference_tag < 0 || p.reference_tag > max_id))
  {
    fail("reference_tag", std::to_string(p.reference_tag),
         "not an id of " + p.tag_family + " (0.." + std::to_string(max_id) + ")");
  }
  if (p.world_frame.empty())
  {
    fail("world_frame", "''", "must not be empty");
  }
  if (p.map_path.empty())
  {
    fail("map_path", "''", "must not be empty");
  }
  if (p.min_frames < static_cast<int>(kMinFramesFloor) || p.min_frames > static_cast<int>(kMaxFramesPerCall))
  {
    fail("min_frames", std::to_string(p.min_frames),
         "must be " + std::to_string(kMinFramesFloor) + ".." + std::to_string(kMaxFramesPerCall));
  }
  if (!(p.timeout > 0.0 && p.timeout <= kMaxTimeout))
  {
    fail("timeout", num(p.timeout), "must be > 0 and <= " + text::fixed(kMaxTimeout, 0) + " (seconds)");
  }
  if (!(p.clock_stall_timeout > 0.0 && std::isfinite(p.clock_stall_timeout)))
  {
    fail("clock_stall_timeout", num(p.clock_stall_timeout), "must be > 0 (seconds)");
  }
  if (p.queue_size < 1)
  {
    fail("queue_size", std::to_string(p.queue_size), "must be >= 1");
  }
  if (!(p.preview_rate >= 0.0 && std::isfinite(p.preview_rate)))
  {
    fail("preview_rate", num(p.preview_rate), "must be >= 0 (Hz; 0 = no ~detections between calls)");
  }

  const QualityGates& g = p.gates;
  if (g.max_hamming < 0 || g.max_hamming > 3)
  {
    fail("max_hamming", std::to_string(g.max_hamming), "must be 0..3");
  }
  if (!(g.min_decision_margin >= 0.0))
  {
    fail("min_decision_margin", num(g.min_decision_margin), "must be >= 0");
  }
  if (!(g.max_reprojection_error > 0.0))
  {
    fail("max_reprojection_error", num(g.max_reprojection_error), "must be > 0 (pixels)");
  }
  if (!(g.max_ambiguity_ratio > 0.0 && g.max_ambiguity_ratio <= 1.0))
  {
    fail("max_ambiguity_ratio", num(g.max_ambiguity_ratio), "must be in (0, 1]");
  }
  if (!(g.max_viewing_angle > 0.0 && g.max_viewing_angle <= M_PI / 2))
  {
    fail("max_viewing_angle", num(g.max_viewing_angle), "must be in (0, pi/2] (radians)");
  }
  if (!(g.min_distance >= 0.0 && g.max_distance > g.min_distance))
  {
    fail("max_distance", num(g.max_distance),
         "must be > ~min_distance (" + num(g.min_distance) + ", metres, both >= 0)");
  }
  if (!(g.image_border >= 0.0))
  {
    fail("image_border", num(g.image_border), "must be >= 0 (pixels)");
  }

  const PairEstimatorParams& e = p.registrar.estimator;
  if (!(e.max_translation_std > 0.0))
  {
    fail("max_translation_std", num(e.max_translation_std), "must be > 0 (metres)");
  }
  if (!(e.max_rotation_std > 0.0))
  {
    fail("max_rotation_std", num(e.max_rotation_std), "must be > 0 (radians)");
  }
  if (!(e.outlier_mad_k > 0.0))
  {
    fail("outlier_mad_k", num(e.outlier_mad_k), "must be > 0");
  }
  if (!(e.min_inlier_fraction > 0.0 && e.min_inlier_fraction <= 1.0))
  {
    fail("min_inlier_fraction", num(e.min_inlier_fraction), "must be in (0, 1]");
  }
  if (!(e.corner_sigma >= 0.0))
  {
    fail("corner_sigma", num(e.corner_sigma), "must be >= 0 (pixels; 0 = estimated)");
  }
  if (!(p.registrar.repeat_max_mahalanobis > 0.0))
  {
    fail("repeat_max_mahalanobis", num(p.registrar.repeat_max_mahalanobis), "must be > 0");
  }
  if (p.base_frame.empty())
  {
    fail("base_frame", "''", "must not be empty (the frame the pressure sensor sits at)");
  }
  const auto positive = [&](const char* name, double v, const std::string& unit)
  {
    if (!(v > 0.0 && std::isfinite(v)))
    {
      fail(name, num(v), "must be > 0 (" + unit + ")");
    }
  };
  positive("water_density", p.water_density, "kg/m^3; 1025 sea water, 1000 fresh water");
  if (!(p.surface_pressure >= 0.0 && std::isfinite(p.surface_pressure)))
  {
    fail("surface_pressure", num(p.surface_pressure), "must be >= 0 (Pa; 101325 at sea level)");
  }
  if (!(p.imu_attitude_sigma > 0.0 && p.imu_attitude_sigma < 0.5))
  {
    fail("imu_attitude_sigma", num(p.imu_attitude_sigma), "must be in (0, 0.5) (radians)");
  }
  if (!(p.registrar.gravity.bias_sigma >= 0.0 && p.registrar.gravity.bias_sigma < 0.5))
  {
    fail("imu_attitude_bias_sigma", num(p.registrar.gravity.bias_sigma), "must be in [0, 0.5) (radians)");
  }
  if (!(p.registrar.gravity.correlation_time >= 0.0 && std::isfinite(p.registrar.gravity.correlation_time)))
  {
    fail("imu_correlation_time", num(p.registrar.gravity.correlation_time), "must be >= 0 (seconds)");
  }
  positive("imu_max_gap", p.imu_max_gap, "seconds");
  positive("pressure_sigma", p.pressure_sigma, "Pa");
  positive("pressure_max_gap", p.pressure_max_gap, "seconds");
  if (p.detector.nthreads < 1)
  {
    fail("nthreads", std::to_string(p.detector.nthreads), "must be >= 1 (detector threads)");
  }
  return errors;
}

void finalise(RegistrationParams* p)
{
  p->registrar.family = p->tag_family;
  p->registrar.world_frame = p->world_frame;
  p->registrar.reference_tag = p->reference_tag;
  p->registrar.tag_size = p->tag_size;
  p->registrar.estimator.min_inliers =
      std::min<unsigned>(p->registrar.estimator.min_inliers, static_cast<unsigned>(std::max(p->min_frames, 1)));
  p->detector.family = p->tag_family;
  p->detector.max_hamming = p->gates.max_hamming;
}

}  // namespace tagloc
