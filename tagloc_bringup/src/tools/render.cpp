/**
 * tagloc_render: renders frames of a scene's sequences to PNG and measures the renderer's speed.
 *
 *   tagloc_render --scene lab [--sequence registration|localisation] [--time T ...] [--out PREFIX]
 *                 [--bench N] [--no-motion-blur] [--detect DECIMATE] [--look-from X Y Z --look-at X Y Z]
 *                 [--sweep FPS]
 *
 * Writes PREFIX_<sequence>_<T>.png for every --time (seconds from the sequence start; default: the middle of the
 * sequence), or PREFIX_view_0.00.png for a still camera at --look-from looking at --look-at (scene frame). With
 * --detect it runs the core detector on each image and compares with the truth; with --bench N it renders N frames
 * spread over the sequence on one thread and prints frames/s in thread CPU time. With --sweep FPS it renders the
 * whole sequence at FPS frames/s (frame seeds as tagloc_make_bags), runs the detector (decimate of --detect, default
 * 2) on every frame and prints the detection statistics against the truth.
 */
#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <ctime>
#include <iostream>
#include <memory>
#include <string>
#include <vector>

#include "tagloc_bringup/renderer.h"
#include "tagloc_bringup/scene.h"
#include "tagloc_bringup/trajectory.h"
#include "tagloc_localisation/detector.h"
#include "tagloc_localisation/tag_pose.h"

using namespace tagloc;
using namespace tagloc::sim;

namespace
{
/// A still camera at `from` looking at `at` (scene frame).
class FixedView : public Trajectory
{
public:
  FixedView(const Eigen::Vector3d& from, const Eigen::Vector3d& at) : T_(lookAt(from, at)) {}
  Eigen::Isometry3d cameraPose(double) const override
  {
    return T_;
  }
  double duration() const override
  {
    return 0.0;
  }

private:
  Eigen::Isometry3d T_;
};

/// CPU time of this thread, s: the renderer's cost on one core, whatever else the machine runs.
double threadCpuSeconds()
{
  timespec ts;
  clock_gettime(CLOCK_THREAD_CPUTIME_ID, &ts);
  return ts.tv_sec + 1e-9 * ts.tv_nsec;
}
}  // namespace

int main(int argc, char** argv)
{
  std::string scene_arg, sequence = "localisation", out;
  std::vector<double> times;
  int bench = 0;
  bool motion_blur = true;
  double detect_decimate = 0.0;
  double sweep_fps = 0.0;
  std::vector<double> look_from, look_at;
  for (int i = 1; i < argc; ++i)
  {
    const std::string a = argv[i];
    const bool has = i + 1 < argc;
    if (a == "--scene" && has)
      scene_arg = argv[++i];
    else if (a == "--sequence" && has)
      sequence = argv[++i];
    else if (a == "--time" && has)
      times.push_back(std::atof(argv[++i]));
    else if (a == "--out" && has)
      out = argv[++i];
    else if (a == "--bench" && has)
      bench = std::atoi(argv[++i]);
    else if (a == "--no-motion-blur")
      motion_blur = false;
    else if (a == "--detect" && has)
      detect_decimate = std::atof(argv[++i]);
    else if (a == "--sweep" && has)
      sweep_fps = std::atof(argv[++i]);
    else if ((a == "--look-from" || a == "--look-at") && i + 3 < argc)
    {
      auto& v = a == "--look-from" ? look_from : look_at;
      for (int k = 0; k < 3; ++k)
      {
        v.push_back(std::atof(argv[++i]));
      }
    }
    else
    {
      std::cerr << "usage: tagloc_render --scene NAME|FILE [--sequence registration|localisation] [--time T ...]\n"
                   "                     [--out PREFIX] [--bench N] [--no-motion-blur] [--detect DECIMATE]\n"
                   "                     [--look-from X Y Z --look-at X Y Z]  (a still camera, scene frame)\n"
                   "                     [--sweep FPS]  (detect along the whole sequence)\n";
      return 2;
    }
  }
  if (scene_arg.empty() || (sequence != "registration" && sequence != "localisation") ||
      look_from.size() != look_at.size())
  {
    std::cerr << "tagloc_render: give --scene and a --sequence of registration or localisation\n";
    return 2;
  }
  cv::setNumThreads(1);  // one core, as the speed target says
  Scene scene;
  std::string error;
  if (!loadScene(resolveScenePath(scene_arg), &scene, &error))
  {
    std::cerr << "tagloc_render: " << error << "\n";
    return 1;
  }
  std::unique_ptr<Trajectory> traj;
  if (look_from.size() == 3 && look_at.size() == 3)
  {
    traj = std::make_unique<FixedView>(Eigen::Vector3d(look_from[0], look_from[1], look_from[2]),
                                       Eigen::Vector3d(look_at[0], look_at[1], look_at[2]));
    sequence = "view";
    if (times.empty())
    {
      times.push_back(0.0);
    }
  }
  else if (sequence == "registration")
  {
    auto r = RegistrationSequence::create(scene, &error);
    if (r)
      traj = std::make_unique<RegistrationSequence>(*r);
  }
  else
  {
    auto l = LocalisationPath::create(scene, &error);
    if (l)
      traj = std::make_unique<LocalisationPath>(*l);
  }
  if (!traj)
  {
    std::cerr << "tagloc_render: " << error << "\n";
    return 1;
  }
  const auto s0 = std::chrono::steady_clock::now();
  Renderer renderer(scene);
  const double setup = std::chrono::duration<double>(std::chrono::steady_clock::now() - s0).count();
  if (times.empty() && !out.empty())
  {
    times.push_back(0.5 * traj->duration());
  }
  for (double t : times)
  {
    const auto poses =
        exposurePoses(*traj, t, scene.exposure, renderer.camera(), motion_blur && scene.effects.motion_blur);
    const cv::Mat img = renderer.render(poses, static_cast<std::uint64_t>(t * 1000));
    char name[64];
    std::snprintf(name, sizeof(name), "_%s_%.2f.png", sequence.c_str(), t);
    const std::string path = (out.empty() ? scene.name : out) + name;
    cv::imwrite(path, img);
    int visible = 0;
    for (const auto& v : tagViews(scene, renderer.camera(), traj->cameraPose(t)))
    {
      visible += v.fully_visible ? 1 : 0;
    }
    std::printf("tagloc_render: wrote %s (t = %.2f s, %zu sub-frame poses, %d tags fully visible)\n", path.c_str(), t,
                poses.size(), visible);
    if (detect_decimate >= 1.0)
    {
      DetectorParams params;
      params.family = scene.family;
      params.quad_decimate = detect_decimate;
      auto detector = Detector::create(params, &error);
      if (!detector)
      {
        std::cerr << "tagloc_render: " << error << "\n";
        return 1;
      }
      const auto views = tagViews(scene, renderer.camera(), traj->cameraPose(t));
      for (const auto& d : detector->detect(img, cv::Rect(), &renderer.camera()))
      {
        const SceneTag* tag = scene.tag(d.id);
        const auto obs = tag ? estimateTagPose(d, tag->size, renderer.camera()) : std::nullopt;
        for (const auto& v : views)
        {
          if (v.id == d.id && obs)
          {
            double corner = 0.0;
            for (int k = 0; k < 4; ++k)
            {
              corner = std::max(corner, (d.corners[k] - v.corners[k]).norm());
            }
            std::printf(
                "  detected tag %d: margin %.0f, max corner error %.2f px, position error %.1f mm, distance "
                "%.2f m\n",
                d.id, d.decision_margin, corner,
                1e3 * (obs->T_cam_tag.translation() - v.T_cam_tag.translation()).norm(), v.distance);
          }
        }
      }
      for (const auto& v : views)
      {
        if (v.fully_visible)
        {
          std::printf("  visible tag %d: %.0f px, %.0f deg off its normal, %.2f m\n", v.id, v.size_px,
                      v.viewing_angle * 180 / M_PI, v.distance);
        }
      }
    }
  }
  if (sweep_fps > 0.0)
  {
    DetectorParams params;
    params.family = scene.family;
    params.quad_decimate = detect_decimate >= 1.0 ? detect_decimate : 2.0;
    auto detector = Detector::create(params, &error);
    if (!detector)
    {
      std::cerr << "tagloc_render: " << error << "\n";
      return 1;
    }
    // frame k at k / fps, seeded as tagloc_make_bags seeds it
    const int frames = static_cast<int>(std::floor(traj->duration() * sweep_fps + 1e-9)) + 1;
    const std::uint64_t seed0 = sequence == "localisation" ? 1000000 : 0;
    int visible = 0, found = 0, frames_visible = 0, frames_missed = 0, false_ids = 0;
    double corner_sum = 0.0, corner_sq = 0.0, corner_max = 0.0, position_sum = 0.0;
    int corners = 0;
    for (int k = 0; k < frames; ++k)
    {
      const double t = k / sweep_fps;
      const auto poses =
          exposurePoses(*traj, t, scene.exposure, renderer.camera(), motion_blur && scene.effects.motion_blur);
      const cv::Mat img = renderer.render(poses, seed0 + static_cast<std::uint64_t>(k));
      const auto views = tagViews(scene, renderer.camera(), traj->cameraPose(t));
      const auto detections = detector->detect(img, cv::Rect(), &renderer.camera());
      int frame_visible = 0, frame_found = 0;
      for (const auto& v : views)
      {
        if (!v.fully_visible)
        {
          continue;
        }
        ++frame_visible;
        for (const auto& d : detections)
        {
          if (d.id != v.id)
          {
            continue;
          }
          ++frame_found;
          for (int c = 0; c < 4; ++c)
          {
            const double e = (d.corners[c] - v.corners[c]).norm();
            corner_sum += e;
            corner_sq += e * e;
            corner_max = std::max(corner_max, e);
            ++corners;
          }
          const SceneTag* tag = scene.tag(d.id);
          const auto obs = tag ? estimateTagPose(d, tag->size, renderer.camera()) : std::nullopt;
          if (obs)
          {
            position_sum += (obs->T_cam_tag.translation() - v.T_cam_tag.translation()).norm();
          }
          break;
        }
      }
      for (const auto& d : detections)
      {
        bool facing = false;
        for (const auto& v : views)
        {
          facing = facing || (v.id == d.id && v.facing);
        }
        false_ids += facing ? 0 : 1;
      }
      visible += frame_visible;
      found += frame_found;
      frames_visible += frame_visible > 0 ? 1 : 0;
      frames_missed += frame_visible > 0 && detections.empty() ? 1 : 0;
    }
    std::printf(
        "tagloc_render: sweep of scene %s, %s sequence, %d frames at %.1f Hz, decimate %.1f: %d of %d fully visible "
        "tags detected, %d of %d frames with a visible tag have no detection, %d detections of tags not facing the "
        "camera; corner error mean %.4f px, RMS %.4f px, max %.3f px (%d corners); mean position error %.2f mm\n",
        scene.name.c_str(), sequence.c_str(), frames, sweep_fps, params.quad_decimate, found, visible, frames_missed,
        frames_visible, false_ids, corners ? corner_sum / corners : 0.0, corners ? std::sqrt(corner_sq / corners) : 0.0,
        corner_max, corners, found ? 1e3 * position_sum / found : 0.0);
  }
  if (bench > 0)
  {
    double total = 0.0, total_single = 0.0, wall = 0.0;
    std::size_t subframes = 0;
    for (int k = 0; k < bench; ++k)
    {
      const double t = traj->duration() * (k + 0.5) / bench;
      const auto poses =
          exposurePoses(*traj, t, scene.exposure, renderer.camera(), motion_blur && scene.effects.motion_blur);
      subframes += poses.size();
      const auto w0 = std::chrono::steady_clock::now();
      double c0 = threadCpuSeconds();
      renderer.render(poses, k);
      total += threadCpuSeconds() - c0;
      wall += std::chrono::duration<double>(std::chrono::steady_clock::now() - w0).count();
      c0 = threadCpuSeconds();
      renderer.render(poses.front(), k);
      total_single += threadCpuSeconds() - c0;
    }
    std::printf(
        "tagloc_render: scene %s %dx%d, %s sequence, %d frames, one thread (CPU time): %.1f frames/s "
        "(%.2f ms/frame) with motion blur, %.2f sub-frames/frame; %.1f frames/s (%.2f ms/frame) one pose per "
        "frame; wall-clock %.2f ms/frame with motion blur; set-up %.2f s\n",
        scene.name.c_str(), scene.width, scene.height, sequence.c_str(), bench, bench / total, 1e3 * total / bench,
        static_cast<double>(subframes) / bench, bench / total_single, 1e3 * total_single / bench, 1e3 * wall / bench,
        setup);
  }
  return 0;
}
