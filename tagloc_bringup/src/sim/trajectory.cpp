#include "tagloc_bringup/trajectory.h"

#include <algorithm>
#include <cmath>
#include <random>

#include "tagloc_bringup/renderer.h"
#include "tagloc_localisation/detector.h"
#include "tagloc_localisation/se3.h"

namespace tagloc
{
namespace sim
{
namespace
{
/// Largest normalised radius seen by the image (over its border), with 5 % slack: points beyond it are outside
/// the image and must not be pushed through the distortion polynomial (which folds back far outside).
double maxNormalisedRadius(const CameraModel& camera)
{
  double r = 0.0;
  const int W = camera.width(), H = camera.height();
  for (int k = 0; k <= 16; ++k)
  {
    const double a = k / 16.0;
    for (const Eigen::Vector2d& px : {Eigen::Vector2d(a * W - 0.5, -0.5), Eigen::Vector2d(a * W - 0.5, H - 0.5),
                                      Eigen::Vector2d(-0.5, a * H - 0.5), Eigen::Vector2d(W - 0.5, a * H - 0.5)})
    {
      r = std::max(r, camera.undistortToNormalised(px).norm());
    }
  }
  return 1.05 * r;
}

double minJerk(double tau)
{
  tau = std::clamp(tau, 0.0, 1.0);
  return tau * tau * tau * (10.0 - 15.0 * tau + 6.0 * tau * tau);
}

Eigen::Isometry3d interpolate(const Eigen::Isometry3d& A, const Eigen::Isometry3d& B, double s)
{
  Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
  T.translation() = (1.0 - s) * A.translation() + s * B.translation();
  T.linear() = quaternionOf(A).slerp(s, quaternionOf(B)).toRotationMatrix();
  return T;
}

/// View of one tag; `rmax` from maxNormalisedRadius.
TagView viewOf(const Scene& scene, const CameraModel& camera, const Eigen::Isometry3d& T_scene_cam, const SceneTag& tag,
               double margin_px, double rmax)
{
  TagView v;
  v.id = tag.id;
  v.size = tag.size;
  v.T_cam_tag = invert(T_scene_cam) * tag.T_scene_tag;
  const Eigen::Isometry3d T_tag_cam = invert(v.T_cam_tag);
  v.distance = v.T_cam_tag.translation().norm();
  const Eigen::Vector3d to_cam = T_tag_cam.translation();
  v.viewing_angle = std::acos(std::clamp(to_cam.z() / std::max(1e-12, to_cam.norm()), -1.0, 1.0));
  const auto black = tagCornersInTagFrame(tag.size);
  const auto printed = tagCornersInTagFrame(tag.size * familyTotalWidthRatio(scene.family));
  bool front = to_cam.z() > 0.0;
  bool inside = true;
  for (int k = 0; k < 4; ++k)
  {
    const Eigen::Vector3d pb = v.T_cam_tag * black[k];
    const Eigen::Vector3d pp = v.T_cam_tag * printed[k];
    if (pb.z() < 0.01 || pp.z() < 0.01)
    {
      front = false;
      inside = false;
      continue;
    }
    v.corners[k] = camera.project(pb);
    const Eigen::Vector2d xy(pp.x() / pp.z(), pp.y() / pp.z());
    if (xy.norm() > rmax)
    {
      inside = false;
      continue;
    }
    const Eigen::Vector2d px = camera.distortNormalised(xy);
    if (px.x() < margin_px - 0.5 || px.y() < margin_px - 0.5 || px.x() > camera.width() - 0.5 - margin_px ||
        px.y() > camera.height() - 0.5 - margin_px)
    {
      inside = false;
    }
  }
  v.facing = front;
  if (front)
  {
    double area = 0.0;
    for (int k = 0; k < 4; ++k)
    {
      const Eigen::Vector2d& a = v.corners[k];
      const Eigen::Vector2d& b = v.corners[(k + 1) % 4];
      area += a.x() * b.y() - a.y() * b.x();
    }
    v.size_px = std::sqrt(std::abs(0.5 * area));
  }
  v.fully_visible = front && inside;
  if (v.fully_visible && !scene.surfaces.empty())
  {
    // occluded when a surface lies between the camera and the tag centre (tags sit on surfaces: 2 % slack)
    const Eigen::Vector3d o = T_scene_cam.translation();
    const SurfaceHit hit = castRay(scene.surfaces, o, tag.T_scene_tag.translation() - o);
    if (hit.t < 0.98 - 0.01 / std::max(v.distance, 1e-3))
    {
      v.fully_visible = false;
    }
  }
  return v;
}
}  // namespace

std::vector<TagView> tagViews(const Scene& scene, const CameraModel& camera, const Eigen::Isometry3d& T_scene_cam,
                              double margin_px)
{
  const double rmax = maxNormalisedRadius(camera);
  std::vector<TagView> out;
  for (const auto& t : scene.tags)
  {
    out.push_back(viewOf(scene, camera, T_scene_cam, t, margin_px, rmax));
  }
  return out;
}

std::optional<Viewpoint> findViewpoint(const Scene& scene, const CameraModel& camera, int parent, int child)
{
  const SceneTag* a = scene.tag(parent);
  const SceneTag* b = scene.tag(child);
  if (!a || !b)
  {
    return std::nullopt;
  }
  const RegistrationSpec& reg = scene.registration;
  const double rmax = maxNormalisedRadius(camera);
  const double margin = reg.image_margin * std::min(camera.width(), camera.height());
  const Eigen::Vector3d mid = 0.5 * (a->T_scene_tag.translation() + b->T_scene_tag.translation());
  const Eigen::Vector3d extent = reg.reach_max - reg.reach_min;
  const double volume = std::max(1e-6, extent.x() * extent.y() * std::max(extent.z(), 0.05));
  const double step = std::max(0.05, std::cbrt(volume / 150000.0));
  std::optional<Viewpoint> best;
  double best_score = -1e300;
  for (double x = reg.reach_min.x(); x <= reg.reach_max.x() + 1e-9; x += step)
  {
    for (double y = reg.reach_min.y(); y <= reg.reach_max.y() + 1e-9; y += step)
    {
      for (double z = reg.reach_min.z(); z <= reg.reach_max.z() + 1e-9; z += step)
      {
        const Eigen::Vector3d p(x, y, z);
        const Eigen::Vector3d dir = (mid - p).normalized();
        if (std::abs(dir.z()) > 0.9)
        {
          continue;
        }
        const Eigen::Isometry3d T = lookAt(p, mid);
        const TagView va = viewOf(scene, camera, T, *a, margin, rmax);
        if (!va.fully_visible || va.viewing_angle > 1.05 || va.size_px < reg.min_tag_pixels)
        {
          continue;
        }
        const TagView vb = viewOf(scene, camera, T, *b, margin, rmax);
        if (!vb.fully_visible || vb.viewing_angle > 1.05 || vb.size_px < reg.min_tag_pixels)
        {
          continue;
        }
        const double size = std::min(va.size_px, vb.size_px);
        const double angle = std::max(va.viewing_angle, vb.viewing_angle);
        const double score = size - 5.0 * angle;
        if (score > best_score)
        {
          best_score = score;
          best = Viewpoint{parent, child, T, size, angle};
        }
      }
    }
  }
  return best;
}

std::optional<RegistrationSequence> RegistrationSequence::create(const Scene& scene, std::string* error)
{
  const CameraModel camera = scene.camera();
  const RegistrationSpec& reg = scene.registration;
  if (reg.pairs.empty())
  {
    if (error)
    {
      *error = scene.source + ": registration: no pairs (the scene needs two tags or more)";
    }
    return std::nullopt;
  }
  RegistrationSequence seq;
  const double rmax = maxNormalisedRadius(camera);
  for (const auto& p : reg.pairs)
  {
    std::optional<Viewpoint> vp;
    if (p.has_viewpoint)
    {
      Viewpoint v{p.parent, p.child, lookAt(p.position, p.look_at), 0.0, 0.0};
      const double margin = reg.image_margin * std::min(camera.width(), camera.height());
      const TagView va = viewOf(scene, camera, v.T_scene_cam, *scene.tag(p.parent), margin, rmax);
      const TagView vb = viewOf(scene, camera, v.T_scene_cam, *scene.tag(p.child), margin, rmax);
      if (va.fully_visible && vb.fully_visible)
      {
        v.min_size_px = std::min(va.size_px, vb.size_px);
        v.max_viewing_angle = std::max(va.viewing_angle, vb.viewing_angle);
        vp = v;
      }
    }
    else
    {
      vp = findViewpoint(scene, camera, p.parent, p.child);
    }
    if (!vp)
    {
      if (error)
      {
        *error = scene.source + ": registration: no reachable camera pose shows both tags " + std::to_string(p.parent) +
                 " and " + std::to_string(p.child) + (p.has_viewpoint ? " (the given position/look_at does not)" : "");
      }
      return std::nullopt;
    }
    seq.viewpoints_.push_back(*vp);
  }
  seq.dwell_ = reg.dwell;
  seq.lead_in_ = 0.3;
  seq.start_ = seq.viewpoints_.front().T_scene_cam;
  seq.start_.translation() -= 0.3 * seq.start_.linear().col(2);
  double t = seq.lead_in_;
  for (std::size_t k = 0; k < seq.viewpoints_.size(); ++k)
  {
    if (k > 0)
    {
      const Eigen::Isometry3d& A = seq.viewpoints_[k - 1].T_scene_cam;
      const Eigen::Isometry3d& B = seq.viewpoints_[k].T_scene_cam;
      const double dist = (B.translation() - A.translation()).norm();
      const double angle = rotationDistance(A, B);
      t += std::max({reg.transit, dist / reg.transit_speed, angle / 2.0});
    }
    seq.dwell_start_.push_back(t);
    t += seq.dwell_;
  }
  seq.duration_ = t;
  seq.jitter_t_ = reg.jitter_translation;
  seq.jitter_r_ = reg.jitter_rotation;
  std::mt19937 rng(scene.seed * 31u + 7u);
  std::uniform_real_distribution<double> uni(0.0, 2.0 * M_PI);
  for (auto& ph : seq.phases_)
  {
    ph = uni(rng);
  }
  return seq;
}

Eigen::Isometry3d RegistrationSequence::nominal(double t) const
{
  if (t <= lead_in_)
  {
    return interpolate(start_, viewpoints_.front().T_scene_cam, minJerk(t / lead_in_));
  }
  for (std::size_t k = 0; k < viewpoints_.size(); ++k)
  {
    const double d0 = dwell_start_[k], d1 = d0 + dwell_;
    if (t <= d1)
    {
      if (t >= d0 || k == 0)
      {
        return viewpoints_[k].T_scene_cam;
      }
      const double t0 = dwell_start_[k - 1] + dwell_;
      return interpolate(viewpoints_[k - 1].T_scene_cam, viewpoints_[k].T_scene_cam, minJerk((t - t0) / (d0 - t0)));
    }
  }
  return viewpoints_.back().T_scene_cam;
}

Eigen::Isometry3d RegistrationSequence::cameraPose(double t) const
{
  t = std::clamp(t, 0.0, duration_);
  static const double kFreq[3] = {0.9, 1.7, 2.9};
  static const double kWeight[3] = {0.6, 0.3, 0.15};
  Vector6d j = Vector6d::Zero();
  for (int dof = 0; dof < 6; ++dof)
  {
    const double amp = dof < 3 ? jitter_t_ : jitter_r_;
    for (int f = 0; f < 3; ++f)
    {
      j[dof] += amp * kWeight[f] * std::sin(2.0 * M_PI * kFreq[f] * t + phases_[dof * 3 + f]);
    }
  }
  return nominal(t) * fromVector(j);
}

PairState RegistrationSequence::pairAt(double t) const
{
  PairState s;
  for (std::size_t k = 0; k < viewpoints_.size(); ++k)
  {
    const double d0 = dwell_start_[k], d1 = d0 + dwell_;
    if (t >= d0 - 1e-9 && t <= d1 + 1e-9)
    {
      s.parent = viewpoints_[k].parent;
      s.child = viewpoints_[k].child;
      s.settled = true;
      s.dwell_remaining = std::max(0.0, d1 - t);
      return s;
    }
  }
  return s;
}

std::optional<LocalisationPath> LocalisationPath::create(const Scene& scene, std::string* error)
{
  const LocalisationSpec& loc = scene.localisation;
  if (loc.waypoints.size() < 2)
  {
    if (error)
    {
      *error = scene.source + ": localisation.waypoints: needs at least 2 waypoints";
    }
    return std::nullopt;
  }
  LocalisationPath path;
  const double t0 = loc.waypoints.front().t;
  for (const auto& w : loc.waypoints)
  {
    path.times_.push_back(w.t - t0);
    path.positions_.push_back(w.position);
    path.targets_.push_back(w.look_at);
  }
  path.duration_ = path.times_.back();
  path.sway_roll_ = loc.sway_roll;
  path.sway_pitch_ = loc.sway_pitch;
  path.sway_period_ = loc.sway_period;
  return path;
}

Eigen::Vector3d LocalisationPath::spline(const std::vector<Eigen::Vector3d>& p, double t) const
{
  const std::size_t n = times_.size();
  std::size_t k = 0;
  while (k + 2 < n && t > times_[k + 1])
  {
    ++k;
  }
  const double ta = times_[k], tb = times_[k + 1], h = tb - ta;
  auto tangent = [&](std::size_t i) -> Eigen::Vector3d
  {
    if (i == 0 || i + 1 == n)
    {
      return Eigen::Vector3d::Zero();  // start and end at rest
    }
    return (p[i + 1] - p[i - 1]) / (times_[i + 1] - times_[i - 1]);
  };
  const double s = std::clamp((t - ta) / h, 0.0, 1.0);
  const double s2 = s * s, s3 = s2 * s;
  return (2 * s3 - 3 * s2 + 1) * p[k] + (s3 - 2 * s2 + s) * h * tangent(k) + (-2 * s3 + 3 * s2) * p[k + 1] +
         (s3 - s2) * h * tangent(k + 1);
}

Eigen::Isometry3d LocalisationPath::cameraPose(double t) const
{
  t = std::clamp(t, 0.0, duration_);
  Eigen::Isometry3d T = lookAt(spline(positions_, t), spline(targets_, t));
  const double w = 2.0 * M_PI / sway_period_;
  const double roll = sway_roll_ * std::sin(w * t), pitch = sway_pitch_ * std::sin(0.77 * w * t + 1.0);
  // optical frame: roll about z (the optical axis), pitch about x
  T.linear() = T.linear() *
               (Eigen::AngleAxisd(roll, Eigen::Vector3d::UnitZ()) * Eigen::AngleAxisd(pitch, Eigen::Vector3d::UnitX()))
                   .toRotationMatrix();
  return T;
}

std::vector<Eigen::Isometry3d> exposurePoses(const Trajectory& trajectory, double t, double exposure,
                                             const CameraModel& camera, bool motion_blur)
{
  if (!motion_blur || exposure <= 0.0)
  {
    return {trajectory.cameraPose(t)};
  }
  const Eigen::Isometry3d A = trajectory.cameraPose(t - 0.5 * exposure);
  const Eigen::Isometry3d B = trajectory.cameraPose(t + 0.5 * exposure);
  const Eigen::Isometry3d T_b_a = invert(B) * A;
  double disp = 0.0;
  const double W = camera.width(), H = camera.height();
  for (const Eigen::Vector2d& px : {Eigen::Vector2d(0.5 * W, 0.5 * H), Eigen::Vector2d(0, 0), Eigen::Vector2d(W, 0),
                                    Eigen::Vector2d(0, H), Eigen::Vector2d(W, H)})
  {
    const Eigen::Vector2d xy((px.x() - camera.cx()) / camera.fx(), (px.y() - camera.cy()) / camera.fy());
    const Eigen::Vector3d p_a = 1.5 * Eigen::Vector3d(xy.x(), xy.y(), 1.0);  // a point 1.5 m deep
    const Eigen::Vector3d p_b = T_b_a * p_a;
    if (p_b.z() <= 0.05)
    {
      disp = 1e3;
      break;
    }
    const Eigen::Vector2d d(camera.fx() * (p_b.x() / p_b.z() - xy.x()), camera.fy() * (p_b.y() / p_b.z() - xy.y()));
    disp = std::max(disp, d.norm());
  }
  const int n = std::clamp(static_cast<int>(std::ceil(disp / 1.5)), 1, 8);
  if (n == 1)
  {
    return {trajectory.cameraPose(t)};
  }
  std::vector<Eigen::Isometry3d> poses;
  for (int k = 0; k < n; ++k)
  {
    poses.push_back(trajectory.cameraPose(t - 0.5 * exposure + exposure * (k + 0.5) / n));
  }
  return poses;
}

}  // namespace sim
}  // namespace tagloc
