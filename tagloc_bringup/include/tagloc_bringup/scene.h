/**
 * @file scene.h
 * @brief Synthetic scene description (ROS-free): camera, tags, background surfaces, image effects and the
 * trajectories of the registration and localisation sequences. Loaded from a scene YAML file
 * (format tagloc_scene/1, schema in docs/SIMULATION.md and at the top of every bundled scene).
 *
 * Frames: `scene` is the scene's own fixed frame (z up); every tag pose is T_scene_tag (tag frame of
 * docs/FRAMES.md: origin at the tag centre, x right, y up as the tag is seen upright, z out of the face).
 * The camera is REP-103 optical, mounted on base_link (REP-103 body) by T_base_cam. The world frame `map` of the
 * ground truth is the reference tag's frame. Lengths in metres, angles in radians, times in seconds, grey levels
 * 0..255.
 */
#pragma once

#include <Eigen/Geometry>
#include <cmath>
#include <map>
#include <optional>
#include <string>
#include <vector>

#include "tagloc_localisation/camera_model.h"
#include "tagloc_localisation/tag_map.h"

namespace tagloc
{
namespace sim
{
/// Lighting of one tag: radiance = exposure_gain * reflectance * (gain + gradient * x / (size / 2)) + offset.
struct TagIllumination
{
  double gain = 1.0;      ///< multiplies the reflectance
  double offset = 0.0;    ///< grey levels added (glare, ambient)
  double gradient = 0.0;  ///< change of gain from the tag centre to its right edge (a shadow across the tag)
};

struct SceneTag
{
  int id = -1;
  double size = 0.0;                                              ///< black border edge, metres
  Eigen::Isometry3d T_scene_tag = Eigen::Isometry3d::Identity();  ///< pose of the tag in the scene frame
  TagIllumination illumination;
};

/// A background surface (drawn with a depth test; tags lie on or in front of them).
struct Surface
{
  enum class Type
  {
    kBoxInside,       ///< axis-aligned box seen from inside (room): min, max
    kCylinderInside,  ///< vertical cylinder seen from inside with floor and top: centre (x, y), radius, min z, max z
    kRectangle,       ///< one-sided-free flat rectangle (panel, bar): pose T_scene_surface, size (x, y) in its plane
  };
  Type type = Type::kBoxInside;
  Eigen::Vector3d min = Eigen::Vector3d::Zero();  ///< box: min corner; cylinder: (centre x, centre y, min z)
  Eigen::Vector3d max = Eigen::Vector3d::Zero();  ///< box: max corner; cylinder: (radius, unused, max z)
  Eigen::Isometry3d T_scene_surface = Eigen::Isometry3d::Identity();  ///< rectangle: its centre, z = normal
  Eigen::Vector2d size = Eigen::Vector2d::Zero();                     ///< rectangle: extent along its x and y
  double albedo = 0.5;                                                ///< mean reflectance 0..1
  double texture = 0.1;   ///< amplitude of the smooth reflectance variation (0..1)
  double gradient = 0.0;  ///< reflectance change per metre of height (scene z), e.g. lighting from above
  int clutter = 0;        ///< number of random dark/bright rectangles and lines painted on it (posters, cables)
  double mesh = 0.0;      ///< > 0: a net (mesh of dark lines) with this cell size, metres
  double texel = 0.01;    ///< texture resolution, metres
};

/// Underwater image formation: I = J exp(-c d) + B (1 - exp(-c d)), d = range to the surface.
struct WaterEffect
{
  double attenuation = 0.0;    ///< c, 1/m (0 = air)
  double backscatter = 0.0;    ///< B, grey level of the veiling light
  double turbidity = 0.0;      ///< forward scatter: blend weight 1 - exp(-turbidity d) of a blurred image
  double scatter_sigma = 3.0;  ///< sigma (pixels) of the forward-scatter blur
};

struct Effects
{
  double noise_sigma = 1.5;      ///< Gaussian sensor noise, grey levels
  double blur_sigma = 0.0;       ///< optical blur (Gaussian PSF) sigma, pixels; 0 = none
  double vignetting = 0.0;       ///< fraction of brightness lost in the image corners (0..1)
  bool motion_blur = true;       ///< average sub-frame poses over the exposure when the camera moves
  int supersample = 32;          ///< sub-samples per edge pixel (anti-aliasing), 1..256
  double exposure_gain = 255.0;  ///< grey level of reflectance 1 under gain 1
  double ink = 0.04;             ///< reflectance of the tags' black
  double paper = 0.90;           ///< reflectance of the tags' white
  WaterEffect water;
};

struct PairSpec
{
  int parent = -1;
  int child = -1;
  bool has_viewpoint = false;                          ///< false: found by a search over reachable camera positions
  Eigen::Vector3d position = Eigen::Vector3d::Zero();  ///< camera position in the scene frame
  Eigen::Vector3d look_at = Eigen::Vector3d::Zero();   ///< point the optical axis goes through
};

struct RegistrationSpec
{
  std::vector<PairSpec> pairs;        ///< empty in the file = consecutive ids, then the last back to the first
  double dwell = 2.4;                 ///< s the camera stays on each pair
  double transit = 0.8;               ///< s of the move between two pairs (at least)
  double transit_speed = 2.5;         ///< m/s average speed limit of a move (a longer move takes longer)
  double jitter_translation = 0.003;  ///< m, amplitude of the hand-held shake
  double jitter_rotation = 0.003;     ///< rad, amplitude of the hand-held shake
  /// Reachable camera positions for the viewpoint search: a box in the scene frame.
  Eigen::Vector3d reach_min = Eigen::Vector3d::Zero();
  Eigen::Vector3d reach_max = Eigen::Vector3d::Zero();
  double min_tag_pixels = 35.0;  ///< a viewpoint must show both tags at least this large (side, pixels)
  double image_margin = 0.05;    ///< fraction of the image width/height kept free at the borders
};

struct Waypoint
{
  double t = 0.0;                                      ///< s from the start of the sequence
  Eigen::Vector3d position = Eigen::Vector3d::Zero();  ///< camera position, scene frame
  Eigen::Vector3d look_at = Eigen::Vector3d::Zero();   ///< where the camera looks
};

struct LocalisationSpec
{
  std::vector<Waypoint> waypoints;  ///< times increasing; the path is a C1 spline through them
  double sway_roll = 0.0;           ///< rad, amplitude of the vehicle's slow roll sway
  double sway_pitch = 0.0;          ///< rad, amplitude of the vehicle's slow pitch sway
  double sway_period = 6.0;         ///< s
};

/**
 * @brief The simulated IMU (tagloc_bringup/inertial.h): rate, mount and the errors of a consumer MEMS AHRS. Noise
 * densities follow the usual IMU data-sheet convention: white noise of standard deviation density * sqrt(rate) per
 * sample, bias random walk of standard deviation random_walk * sqrt(dt) per step dt.
 */
struct ImuSpec
{
  double rate = 100.0;                                           ///< samples per second, Hz
  std::vector<double> mount{0.0, 0.0, 0.0, 0.0, 0.0, 0.0};       ///< x y z yaw pitch roll of imu_link in base_link
  Eigen::Isometry3d T_base_imu = Eigen::Isometry3d::Identity();  ///< the mount as a pose
  double attitude_noise = 0.1 * M_PI / 180.0;  ///< rad, white noise of the roll and pitch error (per axis)
  double attitude_error = 0.1 * M_PI / 180.0;  ///< rad, stationary std of the slow (Gauss-Markov) roll/pitch error
  double attitude_time_constant = 60.0;        ///< s, correlation time of that slow error
  double yaw_noise = 0.2 * M_PI / 180.0;       ///< rad, white noise of the yaw
  double yaw_drift = M_PI / 180.0 / 60.0;      ///< rad/s, linear yaw drift (1 deg/min)
  double yaw_random_walk = 5e-4;               ///< rad/sqrt(s), random walk of the yaw
  double gyro_noise_density = 1.7e-4;          ///< rad/s/sqrt(Hz) (0.01 deg/s/sqrt(Hz))
  double gyro_bias = 0.2 * M_PI / 180.0;       ///< rad/s, std of the constant gyro bias drawn per axis
  double gyro_bias_random_walk = 2e-5;         ///< rad/s/sqrt(s)
  double accel_noise_density = 2e-3;           ///< m/s^2/sqrt(Hz)
  double accel_bias = 0.05;                    ///< m/s^2, std of the constant accelerometer bias drawn per axis
  double accel_bias_random_walk = 3e-4;        ///< m/s^2/sqrt(s)
};

/// The water for the pressure sensor.
struct WaterSpec
{
  double surface_z = 0.0;   ///< m, height of the water surface in the scene frame (default: top of the first room/tank)
  double density = 1025.0;  ///< kg/m^3
  double surface_pressure = 101325.0;  ///< Pa, air pressure at the surface
};

/// The simulated pressure sensor (at the base_link origin).
struct PressureSpec
{
  double rate = 20.0;    ///< samples per second, Hz
  double noise = 150.0;  ///< Pa, white noise std (150 Pa = 1.5 cm of sea water)
  double offset = 0.0;   ///< Pa, constant error added to every sample
};

struct Scene
{
  std::string name;
  std::string source;  ///< file it was read from
  std::string text;    ///< the file's text (copied next to the bags)
  unsigned seed = 1;
  double start_time = 1000.0;  ///< s, stamp of the first frame of every sequence

  // camera
  int width = 0, height = 0;
  double fx = 0, fy = 0, cx = 0, cy = 0;
  std::string distortion_model = "plumb_bob";
  std::vector<double> D;
  double fps = 30.0;
  double exposure = 0.008;                                       ///< shutter open time, s
  Eigen::Isometry3d T_base_cam = Eigen::Isometry3d::Identity();  ///< camera_optical_frame in base_link
  std::vector<double> camera_mount;                              ///< x y z yaw pitch roll as in the file

  std::string family = "tag36h11";
  double tag_size = 0.224;
  int reference_tag = 0;
  std::vector<SceneTag> tags;  ///< sorted by id
  std::vector<Surface> surfaces;
  Effects effects;
  RegistrationSpec registration;
  LocalisationSpec localisation;
  double registration_fps = 10.0;  ///< frame rate of the small test fixtures
  double localisation_fps = 10.0;
  ImuSpec imu;            ///< optional `imu` block (defaults when absent)
  WaterSpec water;        ///< optional `water` block
  PressureSpec pressure;  ///< optional `pressure` block

  CameraModel camera() const;
  const SceneTag* tag(int id) const;
  /// T_scene_map: pose of the world frame (= reference tag frame) in the scene frame.
  Eigen::Isometry3d T_scene_map() const;
  /// The ground-truth map: every tag in the reference tag's frame (format tagloc_map/1), no edges; its gravity (the
  /// scene's -z, sigma 1e-4 rad) and the reference tag's depth below water.surface_z (sigma 1 mm).
  TagMap truthMap() const;
};

/**
 * @brief Parses a scene. Every key is checked (type, range); unknown keys are ignored.
 * @param error set to "<source>: <key>: <problem>" when false is returned
 */
bool sceneFromYaml(const std::string& text, const std::string& source, Scene* scene, std::string* error);

/// Reads and parses a scene file.
bool loadScene(const std::string& path, Scene* scene, std::string* error);

/// Folder of the bundled scenes: <prefix>/share/tagloc_bringup/scenes when this library runs from an install space
/// (<prefix>/lib), otherwise tagloc_bringup/scenes in the source tree.
std::string bundledScenesDir();

/// A name without '/' or ".yaml" is a bundled scene (`lab` -> <bundledScenesDir>/lab.yaml); otherwise a path.
std::string resolveScenePath(const std::string& name_or_path);

}  // namespace sim
}  // namespace tagloc
