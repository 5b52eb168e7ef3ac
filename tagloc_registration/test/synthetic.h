// Synthetic tag views for the registration tests: corners projected from known poses, seeded pixel noise.
#pragma once

#include <Eigen/Geometry>
#include <cmath>
#include <optional>
#include <random>
#include <vector>

#include "tagloc_localisation/camera_model.h"
#include "tagloc_localisation/detector.h"
#include "tagloc_localisation/se3.h"
#include "tagloc_localisation/tag_pose.h"
#include "tagloc_registration/pair_estimator.h"

namespace tagloc
{
namespace test
{
/// The paper's ZED 2i left camera (Table 2).
inline CameraModel labCamera()
{
  return CameraModel::pinhole(1280, 720, 523.9381, 523.9381, 643.8251, 340.0925);
}

/// A tag at position p whose face (tag +z) points along normal, upright (tag +y toward world +z, or +y for floors).
inline Eigen::Isometry3d tagFacing(const Eigen::Vector3d& p, const Eigen::Vector3d& normal)
{
  const Eigen::Vector3d z = normal.normalized();
  Eigen::Vector3d up = std::abs(z.z()) > 0.9 ? Eigen::Vector3d::UnitY() : Eigen::Vector3d::UnitZ();
  const Eigen::Vector3d x = up.cross(z).normalized();
  const Eigen::Vector3d y = z.cross(x);
  Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
  T.linear().col(0) = x;
  T.linear().col(1) = y;
  T.linear().col(2) = z;
  T.translation() = p;
  return T;
}

/// Detection of a tag at T_cam_tag with Gaussian corner noise (pixels).
inline Detection project(int id, const Eigen::Isometry3d& T_cam_tag, double size, const CameraModel& camera,
                         double sigma, std::mt19937& rng)
{
  std::normal_distribution<double> noise(0.0, sigma);
  Detection d;
  d.id = id;
  d.hamming = 0;
  d.decision_margin = 100.0;
  const auto corners = tagCornersInTagFrame(size);
  Eigen::Vector2d c = Eigen::Vector2d::Zero();
  for (int k = 0; k < 4; ++k)
  {
    d.corners[k] = camera.project(T_cam_tag * corners[k]) + Eigen::Vector2d(noise(rng), noise(rng));
    c += d.corners[k] / 4.0;
  }
  d.center = c;
  return d;
}

/// A registration frame of (parent, child) seen from T_world_cam; nothing when a pose cannot be estimated.
inline std::optional<PairFrame> pairFrame(int parent, const Eigen::Isometry3d& T_world_parent, int child,
                                          const Eigen::Isometry3d& T_world_child, const Eigen::Isometry3d& T_world_cam,
                                          double size, const CameraModel& camera, double sigma, std::mt19937& rng,
                                          double stamp = 0.0)
{
  const Eigen::Isometry3d T_cam_world = invert(T_world_cam);
  const auto op =
      estimateTagPose(project(parent, T_cam_world * T_world_parent, size, camera, sigma, rng), size, camera);
  const auto oc = estimateTagPose(project(child, T_cam_world * T_world_child, size, camera, sigma, rng), size, camera);
  if (!op || !oc)
  {
    return std::nullopt;
  }
  PairFrame f;
  f.stamp = stamp;
  f.parent = *op;
  f.child = *oc;
  f.camera = camera;
  return f;
}

/// Ten tags on a ring of radius 3 m facing its centre (like tags on the walls of a room), heights varying.
inline std::vector<Eigen::Isometry3d> ringOfTags(int n = 10, double radius = 3.0)
{
  std::vector<Eigen::Isometry3d> tags;
  for (int i = 0; i < n; ++i)
  {
    const double a = 2.0 * M_PI * i / n;
    const Eigen::Vector3d p(radius * std::cos(a), radius * std::sin(a), 1.0 + 0.3 * std::sin(3.0 * a));
    const Eigen::Vector3d inward(-std::cos(a), -std::sin(a), 0.0);
    // A little yaw and tilt of each tag so that no two are alike.
    Eigen::Isometry3d T = tagFacing(p, inward);
    T.linear() = T.linear() * Eigen::AngleAxisd(0.1 * std::sin(1.7 * i), Eigen::Vector3d::UnitX()).toRotationMatrix() *
                 Eigen::AngleAxisd(0.1 * std::cos(2.3 * i), Eigen::Vector3d::UnitY()).toRotationMatrix();
    tags.push_back(T);
  }
  return tags;
}

/// Frames of a pair from a camera about `standoff` metres in front of the pair's midpoint, with hand-held jitter.
inline std::vector<PairFrame> dwell(int parent, const Eigen::Isometry3d& T_world_parent, int child,
                                    const Eigen::Isometry3d& T_world_child, int frames, double size,
                                    const CameraModel& camera, double sigma, std::mt19937& rng, double standoff = 1.4,
                                    double jitter = 0.03)
{
  const Eigen::Vector3d mid = 0.5 * (T_world_parent.translation() + T_world_child.translation());
  const Eigen::Vector3d normal = (T_world_parent.linear().col(2) + T_world_child.linear().col(2)).normalized();
  std::normal_distribution<double> j(0.0, jitter);
  std::vector<PairFrame> out;
  for (int k = 0; k < frames; ++k)
  {
    const Eigen::Vector3d eye = mid + standoff * normal + Eigen::Vector3d(j(rng), j(rng), j(rng));
    const Eigen::Vector3d target = mid + Eigen::Vector3d(j(rng), j(rng), j(rng));
    auto f = pairFrame(parent, T_world_parent, child, T_world_child, lookAt(eye, target), size, camera, sigma, rng,
                       k / 60.0);
    if (f)
    {
      out.push_back(*f);
    }
  }
  return out;
}

}  // namespace test
}  // namespace tagloc
