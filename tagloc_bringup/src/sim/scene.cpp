#include "tagloc_bringup/scene.h"

#include <yaml-cpp/yaml.h>

#include <dlfcn.h>
#include <algorithm>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <set>
#include <sstream>
#include <stdexcept>

#include "tagloc_localisation/detector.h"
#include "tagloc_localisation/se3.h"

#ifndef TAGLOC_SCENES_DIR
#define TAGLOC_SCENES_DIR ""
#endif

namespace tagloc
{
namespace sim
{
namespace
{
/// Thrown inside the parser, caught in sceneFromYaml and turned into "<source>: <key>: <problem>".
struct ParseError : std::runtime_error
{
  ParseError(const std::string& key, const std::string& what) : std::runtime_error(what), key(key) {}
  std::string key;
};

template <typename T>
T as(const YAML::Node& node, const std::string& key)
{
  try
  {
    return node.as<T>();
  }
  catch (const YAML::Exception&)
  {
    throw ParseError(key, "not a valid value (got '" + YAML::Dump(node) + "')");
  }
}

template <typename T>
T get(const YAML::Node& parent, const std::string& name, const std::string& key, const T& fallback)
{
  if (!parent || !parent[name])
  {
    return fallback;
  }
  return as<T>(parent[name], key);
}

template <typename T>
T need(const YAML::Node& parent, const std::string& name, const std::string& key)
{
  if (!parent || !parent[name])
  {
    throw ParseError(key, "missing");
  }
  return as<T>(parent[name], key);
}

double getNumber(const YAML::Node& parent, const std::string& name, const std::string& key, double fallback, double lo,
                 double hi)
{
  const double v = get<double>(parent, name, key, fallback);
  if (!std::isfinite(v) || v < lo || v > hi)
  {
    std::ostringstream os;
    os << "must be in [" << lo << ", " << hi << "], got " << v;
    throw ParseError(key, os.str());
  }
  return v;
}

Eigen::Vector3d vec3(const YAML::Node& node, const std::string& key)
{
  const auto v = as<std::vector<double>>(node, key);
  if (v.size() != 3 || !std::isfinite(v[0]) || !std::isfinite(v[1]) || !std::isfinite(v[2]))
  {
    throw ParseError(key, "must be a list of 3 finite numbers");
  }
  return Eigen::Vector3d(v[0], v[1], v[2]);
}

/// position + (rpy | quaternion) -> T_scene_x.
Eigen::Isometry3d poseOf(const YAML::Node& node, const std::string& key)
{
  const Eigen::Vector3d t = node["position"] ? vec3(node["position"], key + ".position") : Eigen::Vector3d::Zero();
  Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
  T.translation() = t;
  if (node["rpy"] && node["quaternion"])
  {
    throw ParseError(key, "give rpy or quaternion, not both");
  }
  if (node["rpy"])
  {
    const Eigen::Vector3d rpy = vec3(node["rpy"], key + ".rpy");
    T.linear() = rotationFromRollPitchYaw(rpy.x(), rpy.y(), rpy.z());
  }
  else if (node["quaternion"])
  {
    const auto q = as<std::vector<double>>(node["quaternion"], key + ".quaternion");
    if (q.size() != 4)
    {
      throw ParseError(key + ".quaternion", "must be [x, y, z, w]");
    }
    const Eigen::Quaterniond quat(q[3], q[0], q[1], q[2]);
    if (!(quat.norm() > 1e-9))
    {
      throw ParseError(key + ".quaternion", "must not be zero");
    }
    T = fromTranslationQuaternion(t, quat);
  }
  return T;
}

void parseCamera(const YAML::Node& c, Scene* s)
{
  if (!c)
  {
    throw ParseError("camera", "missing");
  }
  s->width = need<int>(c, "width", "camera.width");
  s->height = need<int>(c, "height", "camera.height");
  if (s->width < 16 || s->height < 16 || s->width > 8192 || s->height > 8192)
  {
    throw ParseError("camera.width", "image size must be 16..8192 pixels");
  }
  s->fx = getNumber(c, "fx", "camera.fx", 0.0, 1e-3, 1e6);
  s->fy = getNumber(c, "fy", "camera.fy", 0.0, 1e-3, 1e6);
  s->cx = getNumber(c, "cx", "camera.cx", 0.0, -1e5, 1e5);
  s->cy = getNumber(c, "cy", "camera.cy", 0.0, -1e5, 1e5);
  s->distortion_model = get<std::string>(c, "distortion_model", "camera.distortion_model", "plumb_bob");
  s->D = get<std::vector<double>>(c, "D", "camera.D", std::vector<double>());
  s->fps = getNumber(c, "fps", "camera.fps", 30.0, 0.1, 1000.0);
  s->exposure = getNumber(c, "exposure", "camera.exposure", 0.008, 0.0, 1.0);
  std::string error;
  if (!CameraModel::create(s->width, s->height, {s->fx, 0, s->cx, 0, s->fy, s->cy, 0, 0, 1}, s->distortion_model, s->D,
                           &error))
  {
    throw ParseError("camera", error);
  }
}

Surface parseSurface(const YAML::Node& n, const std::string& key)
{
  Surface s;
  const std::string type = need<std::string>(n, "type", key + ".type");
  if (type == "box_inside")
  {
    s.type = Surface::Type::kBoxInside;
    s.min = vec3(n["min"], key + ".min");
    s.max = vec3(n["max"], key + ".max");
    if (!((s.max - s.min).minCoeff() > 0.0))
    {
      throw ParseError(key, "max must exceed min on every axis");
    }
  }
  else if (type == "cylinder_inside")
  {
    s.type = Surface::Type::kCylinderInside;
    const auto c = as<std::vector<double>>(need<YAML::Node>(n, "centre", key + ".centre"), key + ".centre");
    if (c.size() != 2)
    {
      throw ParseError(key + ".centre", "must be [x, y]");
    }
    const double r = getNumber(n, "radius", key + ".radius", 0.0, 1e-3, 1e4);
    const double z0 = need<double>(n, "min_z", key + ".min_z");
    const double z1 = need<double>(n, "max_z", key + ".max_z");
    if (!(z1 > z0))
    {
      throw ParseError(key + ".max_z", "must exceed min_z");
    }
    s.min = Eigen::Vector3d(c[0], c[1], z0);
    s.max = Eigen::Vector3d(r, 0.0, z1);
  }
  else if (type == "rectangle")
  {
    s.type = Surface::Type::kRectangle;
    s.T_scene_surface = poseOf(n, key);
    const auto size = as<std::vector<double>>(need<YAML::Node>(n, "size", key + ".size"), key + ".size");
    if (size.size() != 2 || !(size[0] > 0) || !(size[1] > 0))
    {
      throw ParseError(key + ".size", "must be [width, height] > 0");
    }
    s.size = Eigen::Vector2d(size[0], size[1]);
  }
  else
  {
    throw ParseError(key + ".type", "unknown surface type '" + type + "' (box_inside, cylinder_inside, rectangle)");
  }
  s.albedo = getNumber(n, "albedo", key + ".albedo", 0.5, 0.0, 1.0);
  s.texture = getNumber(n, "texture", key + ".texture", 0.1, 0.0, 1.0);
  s.gradient = getNumber(n, "gradient", key + ".gradient", 0.0, -1.0, 1.0);
  s.clutter = static_cast<int>(getNumber(n, "clutter", key + ".clutter", 0, 0, 10000));
  s.mesh = getNumber(n, "mesh", key + ".mesh", 0.0, 0.0, 10.0);
  s.texel = getNumber(n, "texel", key + ".texel", 0.01, 1e-4, 1.0);
  return s;
}

void parseEffects(const YAML::Node& e, Effects* fx)
{
  fx->noise_sigma = getNumber(e, "noise_sigma", "effects.noise_sigma", fx->noise_sigma, 0.0, 100.0);
  fx->blur_sigma = getNumber(e, "blur_sigma", "effects.blur_sigma", fx->blur_sigma, 0.0, 20.0);
  fx->vignetting = getNumber(e, "vignetting", "effects.vignetting", fx->vignetting, 0.0, 1.0);
  fx->motion_blur = get<bool>(e, "motion_blur", "effects.motion_blur", fx->motion_blur);
  fx->supersample = static_cast<int>(getNumber(e, "supersample", "effects.supersample", fx->supersample, 1, 256));
  fx->exposure_gain = getNumber(e, "exposure_gain", "effects.exposure_gain", fx->exposure_gain, 0.0, 1e4);
  fx->ink = getNumber(e, "ink", "effects.ink", fx->ink, 0.0, 1.0);
  fx->paper = getNumber(e, "paper", "effects.paper", fx->paper, 0.0, 1.0);
  if (e && e["water"])
  {
    const YAML::Node w = e["water"];
    fx->water.attenuation = getNumber(w, "attenuation", "effects.water.attenuation", 0.0, 0.0, 100.0);
    fx->water.backscatter = getNumber(w, "backscatter", "effects.water.backscatter", 0.0, 0.0, 255.0);
    fx->water.turbidity = getNumber(w, "turbidity", "effects.water.turbidity", 0.0, 0.0, 100.0);
    fx->water.scatter_sigma = getNumber(w, "scatter_sigma", "effects.water.scatter_sigma", 3.0, 0.1, 50.0);
  }
}

void parseRegistration(const YAML::Node& r, Scene* s)
{
  RegistrationSpec& reg = s->registration;
  if (r && r["pairs"])
  {
    const YAML::Node pairs = r["pairs"];
    for (std::size_t i = 0; i < pairs.size(); ++i)
    {
      const std::string key = "registration.pairs[" + std::to_string(i) + "]";
      PairSpec p;
      if (pairs[i].IsSequence())
      {
        const auto ids = as<std::vector<int>>(pairs[i], key);
        if (ids.size() != 2)
        {
          throw ParseError(key, "must be [parent, child] or {parent, child, position, look_at}");
        }
        p.parent = ids[0];
        p.child = ids[1];
      }
      else
      {
        p.parent = need<int>(pairs[i], "parent", key + ".parent");
        p.child = need<int>(pairs[i], "child", key + ".child");
        if (pairs[i]["position"] || pairs[i]["look_at"])
        {
          p.has_viewpoint = true;
          p.position = vec3(need<YAML::Node>(pairs[i], "position", key + ".position"), key + ".position");
          p.look_at = vec3(need<YAML::Node>(pairs[i], "look_at", key + ".look_at"), key + ".look_at");
        }
      }
      if (!s->tag(p.parent) || !s->tag(p.child) || p.parent == p.child)
      {
        throw ParseError(key, "needs two different ids of the scene's tags");
      }
      reg.pairs.push_back(p);
    }
  }
  if (reg.pairs.empty() && s->tags.size() >= 2)
  {
    for (std::size_t i = 0; i < s->tags.size(); ++i)
    {
      PairSpec p;
      p.parent = s->tags[i].id;
      p.child = s->tags[(i + 1) % s->tags.size()].id;
      reg.pairs.push_back(p);
      if (s->tags.size() == 2)
      {
        break;
      }
    }
  }
  reg.dwell = getNumber(r, "dwell", "registration.dwell", reg.dwell, 0.1, 600.0);
  reg.transit = getNumber(r, "transit", "registration.transit", reg.transit, 0.05, 600.0);
  reg.transit_speed = getNumber(r, "transit_speed", "registration.transit_speed", reg.transit_speed, 0.01, 100.0);
  reg.jitter_translation =
      getNumber(r, "jitter_translation", "registration.jitter_translation", reg.jitter_translation, 0.0, 1.0);
  reg.jitter_rotation = getNumber(r, "jitter_rotation", "registration.jitter_rotation", reg.jitter_rotation, 0.0, 1.0);
  reg.min_tag_pixels = getNumber(r, "min_tag_pixels", "registration.min_tag_pixels", reg.min_tag_pixels, 1.0, 1e4);
  reg.image_margin = getNumber(r, "image_margin", "registration.image_margin", reg.image_margin, 0.0, 0.4);
  if (r && r["reach"])
  {
    reg.reach_min = vec3(need<YAML::Node>(r["reach"], "min", "registration.reach.min"), "registration.reach.min");
    reg.reach_max = vec3(need<YAML::Node>(r["reach"], "max", "registration.reach.max"), "registration.reach.max");
  }
  else
  {
    // default: inside the first box/cylinder surface, 0.3 m from it
    for (const auto& surf : s->surfaces)
    {
      if (surf.type == Surface::Type::kBoxInside)
      {
        reg.reach_min = surf.min + Eigen::Vector3d::Constant(0.3);
        reg.reach_max = surf.max - Eigen::Vector3d::Constant(0.3);
        break;
      }
      if (surf.type == Surface::Type::kCylinderInside)
      {
        const double h = surf.max.x() / std::sqrt(2.0) - 0.3;
        reg.reach_min = Eigen::Vector3d(surf.min.x() - h, surf.min.y() - h, surf.min.z() + 0.3);
        reg.reach_max = Eigen::Vector3d(surf.min.x() + h, surf.min.y() + h, surf.max.z() - 0.3);
        break;
      }
    }
  }
  if (!((reg.reach_max - reg.reach_min).minCoeff() >= 0.0))
  {
    throw ParseError("registration.reach", "give reach {min, max} (no room or tank surface to take it from)");
  }
}

void parseLocalisation(const YAML::Node& l, Scene* s)
{
  LocalisationSpec& loc = s->localisation;
  if (!l)
  {
    return;
  }
  const YAML::Node wps = l["waypoints"];
  double last_t = -1e300;
  for (std::size_t i = 0; wps && i < wps.size(); ++i)
  {
    const std::string key = "localisation.waypoints[" + std::to_string(i) + "]";
    Waypoint w;
    w.t = need<double>(wps[i], "t", key + ".t");
    if (!(w.t > last_t))
    {
      throw ParseError(key + ".t", "times must increase");
    }
    last_t = w.t;
    w.position = vec3(need<YAML::Node>(wps[i], "position", key + ".position"), key + ".position");
    w.look_at = vec3(need<YAML::Node>(wps[i], "look_at", key + ".look_at"), key + ".look_at");
    if ((w.look_at - w.position).norm() < 1e-3)
    {
      throw ParseError(key + ".look_at", "must differ from position");
    }
    loc.waypoints.push_back(w);
  }
  if (loc.waypoints.size() == 1)
  {
    throw ParseError("localisation.waypoints", "needs at least 2 waypoints");
  }
  loc.sway_roll = getNumber(l, "sway_roll", "localisation.sway_roll", 0.0, 0.0, 1.0);
  loc.sway_pitch = getNumber(l, "sway_pitch", "localisation.sway_pitch", 0.0, 0.0, 1.0);
  loc.sway_period = getNumber(l, "sway_period", "localisation.sway_period", 6.0, 0.1, 1e4);
}

std::vector<double> mountOf(const YAML::Node& parent, const std::string& name, const std::string& key,
                            const std::vector<double>& fallback)
{
  const auto mount = get<std::vector<double>>(parent, name, key, fallback);
  if (mount.size() != 6 || !std::all_of(mount.begin(), mount.end(), [](double v) { return std::isfinite(v); }))
  {
    throw ParseError(key, "must be [x, y, z, yaw, pitch, roll] (6 finite numbers)");
  }
  return mount;
}

/// The simulated sensors: `imu`, `water` and `pressure` blocks, all optional (surfaces parsed before).
void parseSensors(const YAML::Node& root, Scene* s)
{
  for (const char* block : {"imu", "water", "pressure"})
  {
    if (root[block] && !root[block].IsMap())
    {
      throw ParseError(block, "must be a map of keys (see the scene schema)");
    }
  }
  const YAML::Node i = root["imu"];
  ImuSpec& imu = s->imu;
  imu.rate = getNumber(i, "rate", "imu.rate", imu.rate, 1.0, 2000.0);
  imu.mount = mountOf(i, "mount", "imu.mount", imu.mount);
  imu.T_base_imu =
      fromXyzYawPitchRoll(imu.mount[0], imu.mount[1], imu.mount[2], imu.mount[3], imu.mount[4], imu.mount[5]);
  imu.attitude_noise = getNumber(i, "attitude_noise", "imu.attitude_noise", imu.attitude_noise, 0.0, 0.5);
  imu.attitude_error = getNumber(i, "attitude_error", "imu.attitude_error", imu.attitude_error, 0.0, 0.5);
  imu.attitude_time_constant =
      getNumber(i, "attitude_time_constant", "imu.attitude_time_constant", imu.attitude_time_constant, 0.01, 1e6);
  imu.yaw_noise = getNumber(i, "yaw_noise", "imu.yaw_noise", imu.yaw_noise, 0.0, 0.5);
  imu.yaw_drift = getNumber(i, "yaw_drift", "imu.yaw_drift", imu.yaw_drift, -0.1, 0.1);
  imu.yaw_random_walk = getNumber(i, "yaw_random_walk", "imu.yaw_random_walk", imu.yaw_random_walk, 0.0, 0.1);
  imu.gyro_noise_density =
      getNumber(i, "gyro_noise_density", "imu.gyro_noise_density", imu.gyro_noise_density, 0.0, 0.1);
  imu.gyro_bias = getNumber(i, "gyro_bias", "imu.gyro_bias", imu.gyro_bias, 0.0, 0.5);
  imu.gyro_bias_random_walk =
      getNumber(i, "gyro_bias_random_walk", "imu.gyro_bias_random_walk", imu.gyro_bias_random_walk, 0.0, 0.1);
  imu.accel_noise_density =
      getNumber(i, "accel_noise_density", "imu.accel_noise_density", imu.accel_noise_density, 0.0, 1.0);
  imu.accel_bias = getNumber(i, "accel_bias", "imu.accel_bias", imu.accel_bias, 0.0, 5.0);
  imu.accel_bias_random_walk =
      getNumber(i, "accel_bias_random_walk", "imu.accel_bias_random_walk", imu.accel_bias_random_walk, 0.0, 1.0);

  // Default water surface: the top of the first room or tank (water to the brim), else the scene origin's height.
  double surface_z = 0.0;
  for (const auto& surf : s->surfaces)
  {
    if (surf.type == Surface::Type::kBoxInside || surf.type == Surface::Type::kCylinderInside)
    {
      surface_z = surf.max.z();
      break;
    }
  }
  const YAML::Node w = root["water"];
  s->water.surface_z = getNumber(w, "surface_z", "water.surface_z", surface_z, -1e4, 1e4);
  s->water.density = getNumber(w, "density", "water.density", s->water.density, 500.0, 2000.0);
  s->water.surface_pressure =
      getNumber(w, "surface_pressure", "water.surface_pressure", s->water.surface_pressure, 0.0, 1e7);

  const YAML::Node p = root["pressure"];
  s->pressure.rate = getNumber(p, "rate", "pressure.rate", s->pressure.rate, 0.1, 1000.0);
  s->pressure.noise = getNumber(p, "noise", "pressure.noise", s->pressure.noise, 0.0, 1e5);
  s->pressure.offset = getNumber(p, "offset", "pressure.offset", s->pressure.offset, -1e6, 1e6);
}

void parseScene(const YAML::Node& root, Scene* s)
{
  const std::string format = need<std::string>(root, "format", "format");
  if (format != "tagloc_scene/1")
  {
    throw ParseError("format", "expected tagloc_scene/1, got " + format);
  }
  s->name = need<std::string>(root, "name", "name");
  s->seed = get<unsigned>(root, "seed", "seed", 1u);
  s->start_time = getNumber(root, "start_time", "start_time", 1000.0, 1.0, 4e9);
  parseCamera(root["camera"], s);
  const auto mount =
      get<std::vector<double>>(root, "camera_mount", "camera_mount", std::vector<double>{0, 0, 0, -1.5708, 0, -1.5708});
  if (mount.size() != 6)
  {
    throw ParseError("camera_mount", "must be [x, y, z, yaw, pitch, roll]");
  }
  s->camera_mount = mount;
  s->T_base_cam = fromXyzYawPitchRoll(mount[0], mount[1], mount[2], mount[3], mount[4], mount[5]);

  s->family = get<std::string>(root, "family", "family", "tag36h11");
  if (familyMaxId(s->family) < 0)
  {
    throw ParseError("family", "unknown tag family '" + s->family + "'");
  }
  s->tag_size = getNumber(root, "tag_size", "tag_size", 0.224, 1e-3, 100.0);
  const YAML::Node tags = root["tags"];
  if (!tags || !tags.IsSequence() || tags.size() == 0)
  {
    throw ParseError("tags", "missing or empty");
  }
  std::set<int> ids;
  for (std::size_t i = 0; i < tags.size(); ++i)
  {
    const std::string key = "tags[" + std::to_string(i) + "]";
    SceneTag t;
    t.id = need<int>(tags[i], "id", key + ".id");
    if (t.id < 0 || t.id > familyMaxId(s->family))
    {
      throw ParseError(key + ".id", "id " + std::to_string(t.id) + " is not in family " + s->family);
    }
    if (!ids.insert(t.id).second)
    {
      throw ParseError(key + ".id", "duplicate id " + std::to_string(t.id));
    }
    t.size = getNumber(tags[i], "size", key + ".size", s->tag_size, 1e-3, 100.0);
    t.T_scene_tag = poseOf(tags[i], key);
    if (tags[i]["illumination"])
    {
      const YAML::Node il = tags[i]["illumination"];
      t.illumination.gain = getNumber(il, "gain", key + ".illumination.gain", 1.0, 0.0, 100.0);
      t.illumination.offset = getNumber(il, "offset", key + ".illumination.offset", 0.0, -255.0, 255.0);
      t.illumination.gradient = getNumber(il, "gradient", key + ".illumination.gradient", 0.0, -10.0, 10.0);
    }
    s->tags.push_back(t);
  }
  std::sort(s->tags.begin(), s->tags.end(), [](const SceneTag& a, const SceneTag& b) { return a.id < b.id; });
  s->reference_tag = get<int>(root, "reference_tag", "reference_tag", s->tags.front().id);
  if (!s->tag(s->reference_tag))
  {
    throw ParseError("reference_tag", "id " + std::to_string(s->reference_tag) + " is not one of the tags");
  }
  const YAML::Node surfaces = root["surfaces"];
  for (std::size_t i = 0; surfaces && i < surfaces.size(); ++i)
  {
    s->surfaces.push_back(parseSurface(surfaces[i], "surfaces[" + std::to_string(i) + "]"));
  }
  parseEffects(root["effects"], &s->effects);
  parseRegistration(root["registration"], s);
  parseLocalisation(root["localisation"], s);
  parseSensors(root, s);
  const YAML::Node fix = root["fixtures"];
  s->registration_fps = getNumber(fix, "registration_fps", "fixtures.registration_fps", 10.0, 0.1, 1000.0);
  s->localisation_fps = getNumber(fix, "localisation_fps", "fixtures.localisation_fps", 10.0, 0.1, 1000.0);
}
}  // namespace

CameraModel Scene::camera() const
{
  std::string error;
  auto cam = CameraModel::create(width, height, {fx, 0, cx, 0, fy, cy, 0, 0, 1}, distortion_model, D, &error);
  return cam ? *cam : CameraModel();
}

const SceneTag* Scene::tag(int id) const
{
  for (const auto& t : tags)
  {
    if (t.id == id)
    {
      return &t;
    }
  }
  return nullptr;
}

Eigen::Isometry3d Scene::T_scene_map() const
{
  const SceneTag* ref = tag(reference_tag);
  return ref ? ref->T_scene_tag : Eigen::Isometry3d::Identity();
}

TagMap Scene::truthMap() const
{
  TagMap map;
  map.family = family;
  map.world_frame = "map";
  map.reference_tag = reference_tag;
  const Eigen::Isometry3d T_map_scene = invert(T_scene_map());
  for (const auto& t : tags)
  {
    MapTag m;
    m.id = t.id;
    m.size = t.size;
    m.T_world_tag = T_map_scene * t.T_scene_tag;
    if (t.id == reference_tag)
    {
      m.T_world_tag = Eigen::Isometry3d::Identity();
    }
    map.tags[t.id] = m;
  }
  // the scene's z is up: gravity along its -z, exactly; the reference tag's depth below the scene's water surface
  MapGravity g;
  g.down = (T_map_scene.linear() * -Eigen::Vector3d::UnitZ()).normalized();
  g.sigma = 1e-4;
  map.gravity = g;
  for (const auto& t : tags)
  {
    if (t.id == reference_tag)
    {
      map.reference_depth = MapDepth{water.surface_z - t.T_scene_tag.translation().z(), 1e-3};
    }
  }
  return map;
}

bool sceneFromYaml(const std::string& text, const std::string& source, Scene* scene, std::string* error)
{
  Scene s;
  s.source = source;
  s.text = text;
  try
  {
    parseScene(YAML::Load(text), &s);
  }
  catch (const ParseError& e)
  {
    if (error)
    {
      *error = source + ": " + e.key + ": " + e.what();
    }
    return false;
  }
  catch (const YAML::Exception& e)
  {
    if (error)
    {
      *error = source + ": YAML syntax: " + e.what();
    }
    return false;
  }
  *scene = std::move(s);
  return true;
}

bool loadScene(const std::string& path, Scene* scene, std::string* error)
{
  std::ifstream in(path);
  if (!in)
  {
    if (error)
    {
      *error = path + ": cannot open the scene file";
    }
    return false;
  }
  std::stringstream ss;
  ss << in.rdbuf();
  return sceneFromYaml(ss.str(), path, scene, error);
}

std::string bundledScenesDir()
{
  // An install space puts this library in <prefix>/lib and the scenes in <prefix>/share/tagloc_bringup/scenes; a
  // devel space has no scenes there, so the source tree's folder (compiled in) is the fallback.
  Dl_info info;
  if (dladdr(reinterpret_cast<void*>(&bundledScenesDir), &info) != 0 && info.dli_fname != nullptr)
  {
    std::error_code ec;
    const std::filesystem::path lib = std::filesystem::canonical(info.dli_fname, ec);
    if (!ec)
    {
      const std::filesystem::path share = lib.parent_path().parent_path() / "share" / "tagloc_bringup" / "scenes";
      if (std::filesystem::is_directory(share, ec))
      {
        return share.string();
      }
    }
  }
  return TAGLOC_SCENES_DIR;
}

std::string resolveScenePath(const std::string& name_or_path)
{
  const bool is_name = name_or_path.find('/') == std::string::npos &&
                       (name_or_path.size() < 5 || name_or_path.substr(name_or_path.size() - 5) != ".yaml");
  return is_name ? bundledScenesDir() + "/" + name_or_path + ".yaml" : name_or_path;
}

}  // namespace sim
}  // namespace tagloc
