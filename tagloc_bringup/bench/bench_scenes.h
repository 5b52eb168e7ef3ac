/**
 * @file bench_scenes.h
 * @brief The benchmark's scenes (shared by the benchmarks and the tracking test): the bundled lab room with its tags
 * replaced by n tags on the south wall, and a slowly swaying camera 2.2 m in front of them; and the benchmarks'
 * comma-separated command-line lists.
 */
#pragma once

#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <sstream>
#include <string>
#include <vector>

#include "tagloc_bringup/scene.h"
#include "tagloc_bringup/trajectory.h"

namespace tagloc
{
namespace bench
{
/// The integers of a comma-separated list ("1,3,6"); an item that is not a number reads as 0.
inline std::vector<int> parseList(const std::string& s)
{
  std::vector<int> out;
  std::stringstream ss(s);
  for (std::string item; std::getline(ss, item, ',');)
  {
    out.push_back(std::atoi(item.c_str()));
  }
  return out;
}

/// The lab scene with `n` tags (ids 0..n-1) on the south wall, facing into the room, in a 3 x 2 grid.
inline sim::Scene benchScene(const sim::Scene& lab, int n)
{
  sim::Scene s = lab;
  s.tags.clear();
  const double xs[3] = {2.2, 2.9, 3.6};
  const double zs[2] = {0.85, 1.55};
  for (int i = 0; i < n; ++i)
  {
    sim::SceneTag t;
    t.id = i;
    t.size = lab.tag_size;
    Eigen::Vector3d p = n == 1   ? Eigen::Vector3d(2.9, 0.005, 1.2)
                        : n <= 3 ? Eigen::Vector3d(xs[i], 0.005, 1.2)
                                 : Eigen::Vector3d(xs[i % 3], 0.005, zs[i / 3]);
    t.T_scene_tag = Eigen::Translation3d(p) * Eigen::AngleAxisd(M_PI, Eigen::Vector3d::UnitZ()) *
                    Eigen::AngleAxisd(M_PI / 2, Eigen::Vector3d::UnitX());
    t.illumination = lab.tags[i % lab.tags.size()].illumination;
    s.tags.push_back(t);
  }
  return s;
}

/// Tag side in pixels of far-tag scene tag `i` of `n` (seen frontally from 2.2 m): 40 px down to 20 px.
inline double farTagPixels(int i, int n)
{
  return 40.0 - 20.0 * i / std::max(1, n - 1);
}

/**
 * The lab scene with `n` (<= 12) small tags (ids 0..n-1) on the south wall in a 4 x 3 grid, sized to be
 * farTagPixels(i) pixels wide from 2.2 m (tag 0 the largest, 40 px; the last 20 px): far tags, without walking away.
 */
inline sim::Scene farScene(const sim::Scene& lab, int n, double fx)
{
  sim::Scene s = lab;
  s.tags.clear();
  for (int i = 0; i < n; ++i)
  {
    sim::SceneTag t;
    t.id = i;
    t.size = farTagPixels(i, n) * 2.2 / fx;
    const Eigen::Vector3d p(1.6 + 0.87 * (i % 4), 0.005, 1.9 - 0.7 * (i / 4));
    t.T_scene_tag = Eigen::Translation3d(p) * Eigen::AngleAxisd(M_PI, Eigen::Vector3d::UnitZ()) *
                    Eigen::AngleAxisd(M_PI / 2, Eigen::Vector3d::UnitX());
    t.illumination = lab.tags[i % lab.tags.size()].illumination;
    s.tags.push_back(t);
  }
  return s;
}

/// Camera pose of frame k of a sequence of `frames` at 60 FPS: a slow sway (periodic in `frames`).
inline Eigen::Isometry3d cameraPose(int k, int frames)
{
  const double a = 2.0 * M_PI * k / frames;
  const Eigen::Vector3d pos(2.9 + 0.25 * std::sin(a), 2.2 + 0.15 * std::sin(2 * a), 1.2 + 0.1 * std::cos(a));
  const Eigen::Vector3d at(2.9 + 0.1 * std::sin(a + 1.0), 0.0, 1.2);
  return lookAt(pos, at);
}

}  // namespace bench
}  // namespace tagloc
