#include "tagloc_bringup/adversarial.h"

#include <algorithm>
#include <cmath>
#include <optional>
#include <random>

#include "tagloc_bringup/trajectory.h"
#include "tagloc_localisation/se3.h"

namespace tagloc
{
namespace sim
{
namespace
{
constexpr double kDeg = 3.14159265358979323846 / 180.0;
constexpr int kAttempts = 3000;  // per part: a scene without such a view gives up quickly

/// A camera position and the point it looks at (scene frame).
struct Shot
{
  Eigen::Vector3d position = Eigen::Vector3d::Zero();
  Eigen::Vector3d look_at = Eigen::Vector3d::Zero();
};

class Planner
{
public:
  Planner(const Scene& scene, const AdversarialOptions& options, unsigned seed)
      : scene_(scene), camera_(scene.camera()), options_(options), rng_(0x9e3779b9u ^ (seed * 2654435761u))
  {
  }

  double uniform(double a, double b)
  {
    return std::uniform_real_distribution<double>(a, b)(rng_);
  }

  const SceneTag& randomTag()
  {
    return scene_.tags[std::uniform_int_distribution<std::size_t>(0, scene_.tags.size() - 1)(rng_)];
  }

  bool inReach(const Eigen::Vector3d& p) const
  {
    const RegistrationSpec& r = scene_.registration;
    return (p.array() >= r.reach_min.array()).all() && (p.array() <= r.reach_max.array()).all();
  }

  /// A unit vector within `max_angle` of the tag's normal (at least `min_angle`), random azimuth.
  Eigen::Vector3d offNormal(const SceneTag& tag, double min_angle, double max_angle)
  {
    const double a = uniform(min_angle, max_angle), az = uniform(0.0, 2.0 * 3.14159265358979323846);
    const Eigen::Vector3d local(std::sin(a) * std::cos(az), std::sin(a) * std::sin(az), std::cos(a));
    return tag.T_scene_tag.linear() * local;
  }

  std::vector<TagView> views(const Shot& s) const
  {
    if (std::abs((s.look_at - s.position).normalized().z()) > 0.95)
    {
      return {};  // lookAt keeps the image level: not straight up or down
    }
    return tagViews(scene_, camera_, lookAt(s.position, s.look_at), options_.margin_px);
  }

  static const TagView* find(const std::vector<TagView>& v, int id)
  {
    for (const TagView& t : v)
    {
      if (t.id == id)
      {
        return &t;
      }
    }
    return nullptr;
  }

  static int fullyVisible(const std::vector<TagView>& v)
  {
    return static_cast<int>(std::count_if(v.begin(), v.end(), [](const TagView& t) { return t.fully_visible; }));
  }

  /// Part 1: one far frontal tag alone in view at both ends of a slow drift.
  bool streak(AdversarialEpisode* e, Shot* a, Shot* b)
  {
    for (int i = 0; i < kAttempts; ++i)
    {
      const SceneTag& tag = randomTag();
      const Eigen::Vector3d c = tag.T_scene_tag.translation();
      const double d = uniform(2.6, 3.9);
      a->position = c + d * offNormal(tag, 0.0, 8.0 * kDeg);
      const Eigen::Vector3d in_plane_x = tag.T_scene_tag.linear().col(0), in_plane_y = tag.T_scene_tag.linear().col(1);
      // near the image centre first; then anywhere in the middle of the image (where other tags near it stay out of
      // the view, as on a frame with tags close together)
      a->look_at =
          i < kAttempts / 2
              ? Eigen::Vector3d(c + uniform(-0.3, 0.3) * in_plane_x + uniform(-0.2, 0.2) * in_plane_y)
              : Eigen::Vector3d(c + d * (uniform(-0.45, 0.45) * in_plane_x + uniform(-0.25, 0.25) * in_plane_y));
      Eigen::Vector3d drift(uniform(-1, 1), uniform(-1, 1), uniform(-0.3, 0.3));
      b->position = a->position + uniform(0.08, 0.25) * drift.normalized();
      b->look_at = a->look_at + uniform(-0.15, 0.15) * in_plane_x + uniform(-0.1, 0.1) * in_plane_y;
      bool ok = inReach(a->position) && inReach(b->position);
      for (const Shot* s : {a, b})
      {
        if (!ok)
        {
          break;
        }
        const auto v = views(*s);
        const TagView* t = find(v, tag.id);
        ok = t && t->fully_visible && fullyVisible(v) == 1 && t->viewing_angle <= 10.0 * kDeg && t->distance >= 2.5 &&
             t->distance <= 4.0;
        if (ok && s == a)
        {
          e->streak_distance = t->distance;
          e->streak_angle = t->viewing_angle;
        }
      }
      if (ok)
      {
        e->streak_tag = tag.id;
        return true;
      }
    }
    return false;
  }

  /// Part 2: from the end of the streak, a pose near it that shows the streak tag and a second usable one.
  bool enter(AdversarialEpisode* e, const Shot& from, Shot* out)
  {
    const SceneTag& first = *scene_.tag(e->streak_tag);
    for (int i = 0; i < kAttempts; ++i)
    {
      const SceneTag& second = randomTag();
      if (second.id == first.id)
      {
        continue;
      }
      const double reach = i < kAttempts / 2 ? 1.0 : 2.0;
      out->position = from.position + Eigen::Vector3d(uniform(-reach, reach), uniform(-reach, reach),
                                                      uniform(-0.4 * reach, 0.4 * reach));
      const double u = uniform(0.3, 0.7);
      out->look_at = (1.0 - u) * first.T_scene_tag.translation() + u * second.T_scene_tag.translation();
      if (!inReach(out->position))
      {
        continue;
      }
      const auto v = views(*out);
      const TagView* a = find(v, first.id);
      const TagView* b = find(v, second.id);
      if (a && b && a->fully_visible && b->fully_visible && b->viewing_angle <= 60.0 * kDeg && b->size_px >= 25.0 &&
          a->viewing_angle <= 60.0 * kDeg && a->size_px >= 25.0)
      {
        e->second_tag = second.id;
        return true;
      }
    }
    return false;
  }

  /// Part 3: a near tag 15-30 deg off its normal at 1.5-2 m beside a far one 55-75 deg off and 20-40 px.
  bool grazing(AdversarialEpisode* e, Shot* a, Shot* b)
  {
    for (int i = 0; i < kAttempts; ++i)
    {
      const SceneTag& near = randomTag();
      const SceneTag& far = randomTag();
      if (near.id == far.id)
      {
        continue;
      }
      const Eigen::Vector3d cn = near.T_scene_tag.translation(), cf = far.T_scene_tag.translation();
      a->position = cn + uniform(1.5, 2.0) * offNormal(near, 15.0 * kDeg, 30.0 * kDeg);
      const double u = uniform(0.2, 0.6);
      a->look_at = (1.0 - u) * cn + u * cf;
      const Eigen::Vector3d drift(uniform(-1, 1), uniform(-1, 1), uniform(-0.3, 0.3));
      b->position = a->position + uniform(0.05, 0.15) * drift.normalized();
      b->look_at = a->look_at + Eigen::Vector3d(uniform(-0.1, 0.1), uniform(-0.1, 0.1), uniform(-0.05, 0.05));
      bool ok = inReach(a->position) && inReach(b->position);
      for (const Shot* s : {a, b})
      {
        if (!ok)
        {
          break;
        }
        const auto v = views(*s);
        const TagView* tn = find(v, near.id);
        const TagView* tf = find(v, far.id);
        ok = tn && tf && tn->fully_visible && tf->fully_visible && tn->viewing_angle >= 12.0 * kDeg &&
             tn->viewing_angle <= 33.0 * kDeg && tf->viewing_angle >= 55.0 * kDeg && tf->viewing_angle <= 75.0 * kDeg &&
             tf->size_px >= 20.0 && tf->size_px <= 40.0;
        if (ok && s == a)
        {
          e->grazing_angle = tf->viewing_angle;
          e->grazing_size_px = tf->size_px;
        }
      }
      if (ok)
      {
        e->near_tag = near.id;
        e->grazing_tag = far.id;
        return true;
      }
    }
    return false;
  }

private:
  const Scene& scene_;
  CameraModel camera_;
  AdversarialOptions options_;
  std::mt19937 rng_;
};

}  // namespace

bool makeAdversarialPath(Scene* scene, const AdversarialOptions& options, std::vector<AdversarialEpisode>* episodes,
                         std::string* error)
{
  episodes->clear();
  std::vector<Waypoint> waypoints;
  double t = 0.0;
  const auto add = [&](const Shot& s, double dt)
  {
    t += dt;
    waypoints.push_back(Waypoint{t, s.position, s.look_at});
  };
  for (unsigned k = 0; k < options.count; ++k)
  {
    const unsigned seed = options.first_seed + k;
    Planner planner(*scene, options, seed);
    AdversarialEpisode e;
    e.seed = seed;
    Shot s1, s2, s3, g1, g2;
    // The streak and the second tag are planned together (a streak with no second tag near it is drawn again); the
    // grazing pair has no such tie. A seed with no grazing pair in the scene keeps parts 1 and 2.
    bool planned = false;
    for (int retry = 0; retry < 3 && !planned; ++retry)
    {
      planned = planner.streak(&e, &s1, &s2) && planner.enter(&e, s2, &s3);
    }
    if (!planned)
    {
      continue;
    }
    const bool graze = planner.grazing(&e, &g1, &g2);
    // between episodes: at most 1.5 m/s
    const double lead =
        waypoints.empty() ? 0.0 : std::max(options.move, (s1.position - waypoints.back().position).norm() / 1.5);
    add(s1, lead);
    e.t_start = t;
    add(s2, options.streak);
    add(s3, options.enter);
    Shot s3b = s3;
    s3b.position += 0.02 * (s3.position - s2.position).normalized();
    add(s3b, options.dwell);
    if (graze)
    {
      add(g1, std::max(options.move, (g1.position - s3b.position).norm() / 1.5));
      add(g2, options.grazing);
    }
    episodes->push_back(e);
  }
  if (episodes->empty())
  {
    if (error)
    {
      *error = scene->name +
               ": no adversarial episode found (no tag can be seen alone, far and frontal, from the reach box)";
    }
    return false;
  }
  scene->localisation.waypoints = waypoints;
  scene->localisation.sway_roll = 0.0;
  scene->localisation.sway_pitch = 0.0;
  return true;
}

}  // namespace sim
}  // namespace tagloc
