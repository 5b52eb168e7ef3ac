/**
 * @file trajectory.h
 * @brief Camera motions of the synthetic sequences (ROS-free) and what the camera sees along them.
 *
 * Times t are seconds from the first frame of the sequence (stamp = Scene::start_time + t). Poses are
 * T_scene_cam (camera optical frame in the scene frame); the vehicle is T_scene_base = T_scene_cam * T_base_cam^-1.
 */
#pragma once

#include <Eigen/Geometry>
#include <array>
#include <optional>
#include <string>
#include <vector>

#include "tagloc_bringup/scene.h"
#include "tagloc_localisation/camera_model.h"
#include "tagloc_localisation/se3.h"  // lookAt

namespace tagloc
{
namespace sim
{
/// What the camera sees of one tag (exact, from the scene geometry).
struct TagView
{
  int id = -1;
  double size = 0.0;
  Eigen::Isometry3d T_cam_tag = Eigen::Isometry3d::Identity();
  std::array<Eigen::Vector2d, 4> corners;  ///< projected black-border corners, pixels, order of tagCornersInTagFrame()
  bool facing = false;         ///< the camera is in front of the tag face and every corner in front of the camera
  bool fully_visible = false;  ///< facing, the whole printed square inside the image (margin applied), not occluded
  double distance = 0.0;       ///< camera to tag centre, m
  double viewing_angle = 0.0;  ///< rad, between the tag normal and the ray tag -> camera
  double size_px = 0.0;        ///< sqrt of the projected black-border area, pixels
};

/// Views of every scene tag from T_scene_cam; `margin_px` is kept free at the image borders for fully_visible.
std::vector<TagView> tagViews(const Scene& scene, const CameraModel& camera, const Eigen::Isometry3d& T_scene_cam,
                              double margin_px = 0.0);

class Trajectory
{
public:
  virtual ~Trajectory() = default;
  /// T_scene_cam at time t (clamped to [0, duration]).
  virtual Eigen::Isometry3d cameraPose(double t) const = 0;
  virtual double duration() const = 0;
};

/// Pair shown by the registration sequence at a time (tagloc_msgs/PairInView).
struct PairState
{
  int parent = -1;
  int child = -1;
  bool settled = false;
  double dwell_remaining = 0.0;
};

struct Viewpoint
{
  int parent = -1;
  int child = -1;
  Eigen::Isometry3d T_scene_cam = Eigen::Isometry3d::Identity();
  double min_size_px = 0.0;        ///< smaller of the two tags' sizes in the image
  double max_viewing_angle = 0.0;  ///< rad
};

/**
 * @brief Finds a camera pose inside reach from which both tags are fully visible (image margin kept), not occluded,
 * at most 60 degrees off their normals and as large as possible (at least min_tag_pixels).
 * @return nothing when no reachable pose shows both.
 */
std::optional<Viewpoint> findViewpoint(const Scene& scene, const CameraModel& camera, int parent, int child);

/**
 * @brief Registration sequence: a short approach, then for each pair a dwell on its viewpoint with hand-held
 * jitter, then a minimum-jerk move to the next pair's viewpoint. Jitter (sum of sinusoids, seeded) runs all along.
 */
class RegistrationSequence : public Trajectory
{
public:
  /// @param error says which pair has no viewpoint when nothing is returned
  static std::optional<RegistrationSequence> create(const Scene& scene, std::string* error);

  Eigen::Isometry3d cameraPose(double t) const override;
  double duration() const override
  {
    return duration_;
  }
  PairState pairAt(double t) const;
  const std::vector<Viewpoint>& viewpoints() const
  {
    return viewpoints_;
  }
  /// Start and end (s) of the dwell on pair k.
  std::pair<double, double> dwell(std::size_t k) const
  {
    return {dwell_start_[k], dwell_start_[k] + dwell_};
  }

private:
  Eigen::Isometry3d nominal(double t) const;
  std::vector<Viewpoint> viewpoints_;
  std::vector<double> dwell_start_;
  double dwell_ = 0.0;
  double lead_in_ = 0.0;
  double duration_ = 0.0;
  Eigen::Isometry3d start_ = Eigen::Isometry3d::Identity();
  double jitter_t_ = 0.0, jitter_r_ = 0.0;
  std::array<double, 18> phases_{};
};

/// Localisation path: C1 cubic spline through the waypoints' positions and look-at points, plus a slow sway.
class LocalisationPath : public Trajectory
{
public:
  /// @param error set when the scene has fewer than two waypoints
  static std::optional<LocalisationPath> create(const Scene& scene, std::string* error);
  Eigen::Isometry3d cameraPose(double t) const override;
  double duration() const override
  {
    return duration_;
  }

private:
  Eigen::Vector3d spline(const std::vector<Eigen::Vector3d>& p, double t) const;
  std::vector<double> times_;
  std::vector<Eigen::Vector3d> positions_, targets_;
  double duration_ = 0.0;
  double sway_roll_ = 0.0, sway_pitch_ = 0.0, sway_period_ = 1.0;
};

/**
 * @brief Poses spread over the exposure centred on t, for motion blur: one pose when motion blur is off or the image
 * moves less than 1.5 px during the exposure, else one sub-frame pose per 1.5 px of motion (at most 8), evenly spaced.
 */
std::vector<Eigen::Isometry3d> exposurePoses(const Trajectory& trajectory, double t, double exposure,
                                             const CameraModel& camera, bool motion_blur);

}  // namespace sim
}  // namespace tagloc
