/**
 * @file bench_localisation.cpp
 * @brief tagloc_bench_localisation: per-frame cost of the localiser on rendered 1280x720 frames (ROS-free).
 *
 *   tagloc_bench_localisation [--frames F] [--repeat R] [--map-out FILE] [--threads LIST]
 *
 * Scenes: the bundled lab room with its tags replaced by 1, 3 or 6 tags on the south wall, seen by a camera 2.2 m away
 * that sways slowly (a periodic 60 FPS sequence of F frames, played R times in a row). For each scene and each
 * count of detector threads in LIST (default 1,2; libapriltag 3.3.0's worker pool can crash with 2, and bench.sh
 * then runs the benchmark again with 1) it times, in the same run, the plain full-frame path (quad_decimate 2 on every
 * frame) and the tracking path (tagloc::TagTracker at its defaults: windows around the predicted map tags at
 * quad_decimate 2, full frame every 60 frames and on loss; "tracking d1": windows at quad_decimate 1): detection, pose
 * per tag (tagloc::estimateTagPose), fused pose (tagloc::Localiser) and the whole per-frame work (detection + tag poses
 * + fused pose + prediction), p50/p95 and frames/s. Then the same with a 587-tag map (the scene's tags plus 581 out of
 * view) against a 10-tag map, the load time of a 587-tag map file, and the renderer's frames/s. Reports only; asserts
 * nothing.
 */
#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <iostream>
#include <map>
#include <memory>
#include <numeric>
#include <string>
#include <thread>
#include <utility>
#include <vector>

#include "bench_scenes.h"
#include "tagloc_bringup/renderer.h"
#include "tagloc_bringup/scene.h"
#include "tagloc_bringup/trajectory.h"
#include "tagloc_localisation/fused_pose.h"
#include "tagloc_localisation/se3.h"
#include "tagloc_localisation/tag_map.h"
#include "tagloc_localisation/tag_pose.h"
#include "tagloc_localisation/tag_tracker.h"

using namespace tagloc;
using Clock = std::chrono::steady_clock;

namespace
{
double ms(Clock::time_point a, Clock::time_point b)
{
  return std::chrono::duration<double, std::milli>(b - a).count();
}

std::string cpuModel()
{
  std::ifstream f("/proc/cpuinfo");
  std::string line;
  while (std::getline(f, line))
  {
    if (line.rfind("model name", 0) == 0)
    {
      return line.substr(line.find(':') + 2);
    }
  }
  return "unknown";
}

double percentile(std::vector<double> v, double p)
{
  if (v.empty())
  {
    return 0.0;
  }
  std::sort(v.begin(), v.end());
  const double idx = p * (v.size() - 1);
  const std::size_t i = static_cast<std::size_t>(idx);
  const double f = idx - i;
  return i + 1 < v.size() ? v[i] * (1 - f) + v[i + 1] * f : v[i];
}

double mean(const std::vector<double>& v)
{
  return v.empty() ? 0.0 : std::accumulate(v.begin(), v.end(), 0.0) / v.size();
}

/// Tags fully in the image (all corners inside, in front, facing the camera), from the scene's truth.
int tagsInView(const sim::Scene& scene, const CameraModel& camera, const Eigen::Isometry3d& T_scene_cam)
{
  int n = 0;
  for (const auto& t : scene.tags)
  {
    const Eigen::Isometry3d T_cam_tag = invert(T_scene_cam) * t.T_scene_tag;
    if (T_cam_tag.linear().col(2).dot(-T_cam_tag.translation()) <= 0)
    {
      continue;
    }
    bool inside = true;
    for (const auto& c : tagCornersInTagFrame(t.size))
    {
      const Eigen::Vector3d p = T_cam_tag * c;
      const Eigen::Vector2d uv = p.z() > 0 ? camera.project(p) : Eigen::Vector2d(-1, -1);
      inside = inside && uv.x() >= 0 && uv.y() >= 0 && uv.x() < camera.width() && uv.y() < camera.height();
    }
    n += inside;
  }
  return n;
}

/// The truth map of `scene` padded with out-of-view tags up to `total` tags (ids n..total-1): behind the camera and
/// far to the sides, half of them facing the camera's side of the room.
TagMap paddedMap(const sim::Scene& scene, int total)
{
  TagMap map = scene.truthMap();
  const Eigen::Isometry3d T_map_scene = invert(scene.T_scene_map());
  int id = static_cast<int>(scene.tags.size());
  for (int k = 0; id < total; ++k, ++id)
  {
    MapTag t;
    t.id = id;
    t.size = scene.tag_size;
    const double x = -40.0 + 2.0 * (k % 41);
    const double y = 4.0 + 2.0 * (k / 41);
    const double yaw = (k % 2) ? 0.0 : M_PI;
    const Eigen::Isometry3d T_scene_tag = Eigen::Translation3d(x, y, 1.0 + 0.3 * (k % 3)) *
                                          Eigen::AngleAxisd(yaw, Eigen::Vector3d::UnitZ()) *
                                          Eigen::AngleAxisd(M_PI / 2, Eigen::Vector3d::UnitX());
    t.T_world_tag = T_map_scene * T_scene_tag;
    map.tags[id] = t;
    if (id > 0)
    {
      MapEdge e;
      e.parent = id - 1;
      e.child = id;
      e.frames = 30;
      e.T_parent_child = invert(map.tags[id - 1].T_world_tag) * t.T_world_tag;
      e.translation_std = 0.002;
      e.rotation_std = 0.002;
      map.edges.push_back(e);
    }
  }
  return map;
}

struct Stats
{
  std::vector<double> detect, pose_per_tag, fused, total, predict;
  int full_frames = 0, lost = 0, frames = 0, poses = 0;
  double tags_detected = 0, windows = 0, window_px = 0;
};

/// Runs the per-frame work of the localisation callback on the frames.
Stats run(const std::vector<cv::Mat>& images, const CameraModel& camera, const TagMap& map,
          const Eigen::Isometry3d& T_base_cam, const DetectorParams& dp, const TagTrackerParams& tp, int repeat)
{
  std::string error;
  auto tracker = TagTracker::create(dp, tp, &error);
  if (!tracker)
  {
    std::cerr << "tracker: " << error << "\n";
    std::exit(2);
  }
  tracker->setMap(map);
  LocaliserParams lp;
  lp.corner_sigma_px = 0.1;
  Localiser localiser(lp);
  Stats s;
  const int F = static_cast<int>(images.size());
  double stamp = 1000.0;
  for (int r = 0; r < repeat; ++r)
  {
    for (int k = 0; k < F; ++k, stamp += 1.0 / 60.0)
    {
      const cv::Mat& img = images[k];
      const auto t0 = Clock::now();
      const TrackedFrame tf = tracker->detect(img, camera, stamp);
      const auto t1 = Clock::now();
      std::vector<TagObservation> obs;
      for (const Detection& d : tf.detections)
      {
        const auto it = map.tags.find(d.id);
        auto o = estimateTagPose(d, it != map.tags.end() ? it->second.size : 0.224, camera);
        if (o)
        {
          obs.push_back(*o);
        }
      }
      const auto t2 = Clock::now();
      const PoseEstimate e = localiser.estimate(obs, map, camera, T_base_cam, stamp);
      if (e.valid)
      {
        tracker->update(e.T_world_cam, stamp);
      }
      const auto t3 = Clock::now();
      s.detect.push_back(ms(t0, t1) - tf.predict_ms);
      s.predict.push_back(tf.predict_ms);
      if (!tf.detections.empty())
      {
        s.pose_per_tag.push_back(ms(t1, t2) / tf.detections.size());
      }
      s.fused.push_back(ms(t2, t3));
      s.total.push_back(ms(t0, t3));
      s.full_frames += tf.full_frame;
      s.lost += tf.lost;
      s.poses += e.valid;
      s.tags_detected += tf.detections.size();
      s.windows += tf.windows.size();
      for (const auto& w : tf.windows)
      {
        s.window_px += w.area();
      }
      ++s.frames;
    }
  }
  return s;
}

void printRow(const std::string& label, const Stats& s)
{
  std::printf("| %-28s | %5.2f / %5.2f | %5.3f | %5.3f | %5.2f / %5.2f | %6.1f | %5.1f | %3d/%d | %4.1f |\n",
              label.c_str(), percentile(s.detect, 0.5), percentile(s.detect, 0.95), percentile(s.pose_per_tag, 0.5),
              percentile(s.fused, 0.5), percentile(s.total, 0.5), percentile(s.total, 0.95), 1000.0 / mean(s.total),
              s.tags_detected / s.frames, s.full_frames, s.frames, 1000.0 * mean(s.predict));
}
}  // namespace

int main(int argc, char** argv)
{
  int frames = 40, repeat = 3;
  std::string map_out = "/tmp/tagloc_bench_map587.yaml";
  std::vector<int> thread_counts{1, 2};
  for (int i = 1; i < argc; ++i)
  {
    const std::string a = argv[i];
    if (a == "--frames" && i + 1 < argc)
      frames = std::atoi(argv[++i]);
    else if (a == "--repeat" && i + 1 < argc)
      repeat = std::atoi(argv[++i]);
    else if (a == "--map-out" && i + 1 < argc)
      map_out = argv[++i];
    else if (a == "--threads" && i + 1 < argc)
    {
      thread_counts = tagloc::bench::parseList(argv[++i]);
      if (thread_counts.empty() ||
          std::any_of(thread_counts.begin(), thread_counts.end(), [](int t) { return t < 1 || t > 64; }))
      {
        std::cerr << "--threads: a comma-separated list of thread counts 1-64, got '" << argv[i] << "'\n";
        return 2;
      }
    }
    else
    {
      std::cerr << "usage: tagloc_bench_localisation [--frames F] [--repeat R] [--map-out FILE] [--threads LIST]\n";
      return 2;
    }
  }
  sim::Scene lab;
  std::string error;
  if (!sim::loadScene(sim::resolveScenePath("lab"), &lab, &error))
  {
    std::cerr << error << "\n";
    return 2;
  }
  lab.effects.motion_blur = false;
  std::printf("CPU: %s (%u hardware threads)\n", cpuModel().c_str(), std::thread::hardware_concurrency());
  std::printf("frames: 1280x720 lab scene renders, %d-frame 60 FPS sway played %d times in a row\n\n", frames, repeat);

  // Render the sequences.
  std::map<int, std::vector<cv::Mat>> images;
  std::map<int, sim::Scene> scenes;
  std::map<int, std::vector<int>> in_view;
  double render_s = 0.0;
  int rendered = 0;
  for (int n : {1, 3, 6})
  {
    scenes[n] = tagloc::bench::benchScene(lab, n);
    sim::Renderer renderer(scenes[n]);
    for (int k = 0; k < frames; ++k)
    {
      const Eigen::Isometry3d T_scene_cam = tagloc::bench::cameraPose(k, frames);
      const auto t0 = Clock::now();
      images[n].push_back(renderer.render(T_scene_cam, 1000u * n + k));
      render_s += ms(t0, Clock::now()) / 1000.0;
      ++rendered;
      in_view[n].push_back(tagsInView(scenes[n], renderer.camera(), T_scene_cam));
    }
  }
  const CameraModel camera = lab.camera();
  const Eigen::Isometry3d T_base_cam = lab.T_base_cam;

  std::printf(
      "Per-frame work of the localisation callback (ms; detection excludes the prediction; pose = per tag;\n"
      "total = prediction + detection + tag poses + fused pose). Tags in view (truth, fully inside): ");
  for (int n : {1, 3, 6})
  {
    std::printf("%d-tag scene %d..%d  ", n, *std::min_element(in_view[n].begin(), in_view[n].end()),
                *std::max_element(in_view[n].begin(), in_view[n].end()));
  }
  std::printf(
      "\n\n| scene / threads / path       | detect p50 / p95 | pose/tag p50 | fused p50 | total p50 / p95 "
      "| frames/s | tags found | full frames | predict us |\n|---|---|---|---|---|---|---|---|---|\n");
  std::map<std::string, Stats> results;
  for (int n : {1, 3, 6})
  {
    const TagMap map = paddedMap(scenes[n], 10);
    for (int threads : thread_counts)
    {
      DetectorParams dp;
      dp.nthreads = threads;
      dp.quad_decimate = 2.0;
      TagTrackerParams plain;
      plain.enabled = false;
      TagTrackerParams tracking;
      const std::string key = std::to_string(n) + " tags / " + std::to_string(threads) + " thr";
      results[key + " / full"] = run(images[n], camera, map, T_base_cam, dp, plain, repeat);
      printRow(key + " / full d2", results[key + " / full"]);
      results[key + " / track"] = run(images[n], camera, map, T_base_cam, dp, tracking, repeat);
      printRow(key + " / tracking", results[key + " / track"]);
      TagTrackerParams tracking_d1;
      tracking_d1.window_quad_decimate = 1.0;
      printRow(key + " / tracking d1", run(images[n], camera, map, T_base_cam, dp, tracking_d1, repeat));
    }
  }
  std::printf(
      "\nSpeed-up of the tracking path over the plain full-frame path (same run, ratio of total p50 / of mean):\n");
  for (int n : {1, 3, 6})
  {
    for (int threads : thread_counts)
    {
      const std::string key = std::to_string(n) + " tags / " + std::to_string(threads) + " thr";
      const Stats& f = results[key + " / full"];
      const Stats& t = results[key + " / track"];
      std::printf(
          "  %s: p50 %.2f ms -> %.2f ms = x%.1f; mean x%.1f; mean window area %.0f px (%.1f%% of the image), "
          "%.1f windows/frame\n",
          key.c_str(), percentile(f.total, 0.5), percentile(t.total, 0.5),
          percentile(f.total, 0.5) / percentile(t.total, 0.5), mean(f.total) / mean(t.total),
          t.window_px / std::max(1, t.frames - t.full_frames),
          100.0 * t.window_px / std::max(1, t.frames - t.full_frames) / (1280.0 * 720.0),
          t.windows / std::max(1, t.frames - t.full_frames));
    }
  }

  // Tracking parameters (the defaults are chosen from this table).
  std::printf(
      "\nTracking parameters (6-tag scene, 1 thread; default margin %.2f, min margin %.0f px, full frame every "
      "%d)\n\n| tracking_margin / full_frame_every | detect p50 / p95 | pose/tag p50 | fused p50 | total p50 / "
      "p95 | frames/s | tags found | full frames | predict us |\n|---|---|---|---|---|---|---|---|---|\n",
      TagTrackerParams().margin_fraction, TagTrackerParams().min_margin_px, TagTrackerParams().full_frame_every);
  {
    const TagMap map = paddedMap(scenes[6], 10);
    DetectorParams dp;
    for (const auto& mf : std::vector<std::pair<double, int>>{{0.15, 60}, {0.25, 60}, {0.5, 60}, {0.5, 30}, {0.5, 120}})
    {
      TagTrackerParams tp;
      tp.margin_fraction = mf.first;
      tp.full_frame_every = mf.second;
      char label[64];
      std::snprintf(label, sizeof(label), "margin %.2f / every %d", mf.first, mf.second);
      printRow(label, run(images[6], camera, map, T_base_cam, dp, tp, repeat));
    }
  }

  // Scale: the same 6-tag frames with a 10-tag and a 587-tag map.
  std::printf(
      "\nMap size (6-tag scene, 1 thread, tracking path): the scene's tags plus out-of-view tags\n\n"
      "| scene / threads / path       | detect p50 / p95 | pose/tag p50 | fused p50 | total p50 / p95 "
      "| frames/s | tags found | full frames | predict us |\n|---|---|---|---|---|---|---|---|---|\n");
  for (int total : {10, 587})
  {
    DetectorParams dp;
    dp.nthreads = 1;
    const TagMap map = paddedMap(scenes[6], total);
    const Stats s = run(images[6], camera, map, T_base_cam, dp, TagTrackerParams(), repeat);
    printRow(std::to_string(total) + "-tag map / tracking", s);
    TagTrackerParams plain;
    plain.enabled = false;
    printRow(std::to_string(total) + "-tag map / full d2", run(images[6], camera, map, T_base_cam, dp, plain, repeat));
  }

  // Small tags: recall against quad_decimate 1 on the far-tag scene (12 tags of 40 down to 20 px), as rendered and
  // with the optics of a real camera under water (blur, more noise).
  for (const auto& [blur, noise] :
       std::vector<std::pair<double, double>>{{lab.effects.blur_sigma, lab.effects.noise_sigma}, {1.2, 4.0}})
  {
    sim::Scene far = tagloc::bench::farScene(lab, 12, lab.camera().fx());
    far.effects.blur_sigma = blur;
    far.effects.noise_sigma = noise;
    sim::Renderer renderer(far);
    const TagMap map = far.truthMap();
    const Eigen::Isometry3d T_map_scene = invert(far.T_scene_map());
    struct Row
    {
      std::string label;
      int found = 0, of = 0;
      std::vector<double> ms;
      std::map<int, int> by_tag;
    };
    std::vector<Row> rows(6);
    rows[0].label = "full frame d1 (reference)";
    rows[1].label = "full frame d1.5";
    rows[2].label = "full frame d2 (quad_decimate default)";
    rows[3].label = "full frame d3";
    rows[4].label = "windows, small_tag 48 px (default)";
    rows[5].label = "windows, all at d2 (small_tag 0)";
    std::vector<std::unique_ptr<Detector>> full;
    for (double d : {1.0, 1.5, 2.0, 3.0})
    {
      DetectorParams dp;
      dp.quad_decimate = d;
      full.push_back(Detector::create(dp, &error));
    }
    TagTrackerParams small_default, small_off;
    small_off.small_tag_px = 0.0;
    auto track_default = TagTracker::create(DetectorParams(), small_default, &error);
    auto track_off = TagTracker::create(DetectorParams(), small_off, &error);
    track_default->setMap(map);
    track_off->setMap(map);
    const int n_far = std::max(8, frames / 2);
    for (int k = 0; k < n_far; ++k)
    {
      const Eigen::Isometry3d T_scene_cam = tagloc::bench::cameraPose(k * frames / n_far, frames);
      const cv::Mat img = renderer.render(T_scene_cam, 9000u + k);
      std::vector<std::vector<Detection>> got(6);
      for (int r = 0; r < 4; ++r)
      {
        const auto t0 = Clock::now();
        got[r] = full[r]->detect(img, cv::Rect(), &camera);
        rows[r].ms.push_back(ms(t0, Clock::now()));
      }
      for (int r = 4; r < 6; ++r)
      {
        TagTracker& t = *(r == 4 ? track_default : track_off);
        t.reset();
        t.update(T_map_scene * T_scene_cam, 1.0 + k);  // the true pose: the windows of a tracked camera
        const auto t0 = Clock::now();
        got[r] = t.track(img, camera, 1.0 + k).detections;
        rows[r].ms.push_back(ms(t0, Clock::now()));
      }
      for (int r = 0; r < 6; ++r)
      {
        for (const Detection& ref : got[0])
        {
          const bool hit =
              std::any_of(got[r].begin(), got[r].end(), [&](const Detection& d) { return d.id == ref.id; });
          rows[r].found += hit;
          rows[r].by_tag[ref.id] += hit;
          ++rows[r].of;
        }
      }
    }
    std::printf(
        "\nSmall tags: recall against quad_decimate 1 on the far-tag scene (12 tags from 40 px (tag 0) down to 20 px "
        "(tag 11), %d views of the sway, optical blur sigma %.1f px, noise %.1f grey levels; windows: "
        "TagTracker::track with the true pose)\n\n| detector | found / found by d1 | recall | ms p50 | per tag (of %d "
        "views), 40 px ... 20 px |\n|---|---|---|---|---|\n",
        n_far, blur, noise, n_far);
    for (const Row& r : rows)
    {
      std::string per_tag;
      for (int id = 0; id < 12; ++id)
      {
        per_tag += std::to_string(r.by_tag.count(id) ? r.by_tag.at(id) : 0) + (id < 11 ? " " : "");
      }
      std::printf("| %s | %d / %d | %.1f %% | %.2f | %s |\n", r.label.c_str(), r.found, r.of,
                  100.0 * r.found / std::max(1, r.of), percentile(r.ms, 0.5), per_tag.c_str());
    }
  }

  // Acquisition (the full frame in the callback when nothing is tracked): coarse first, quad_decimate 2 only when the
  // coarse pass finds no map tag (TagTracker::acquire) against quad_decimate 2 alone, on the same frames.
  {
    std::printf(
        "\nAcquisition (TagTracker::acquire, 1 thread; found = map tags, of those the d2 full frame finds):\n\n"
        "| scene | acquisition | ms p50 / p95 / max | found / of d2 | fell back to d2 |\n|---|---|---|---|---|\n");
    for (int n : {1, 3, 6})
    {
      const TagMap map = scenes[n].truthMap();
      for (double coarse : {0.0, 3.0, 4.0})
      {
        TagTrackerParams tp;
        tp.acquisition_quad_decimate = coarse;
        DetectorParams dp;
        auto tracker = TagTracker::create(dp, tp, &error);
        if (!tracker)
        {
          std::cerr << error << "\n";
          return 2;
        }
        tracker->setMap(map);
        std::vector<double> t;
        int found = 0, of = 0, fell = 0;
        for (const cv::Mat& image : images[n])
        {
          bool fell_back = false;
          const auto t0 = Clock::now();
          const std::vector<Detection> d = tracker->acquire(image, camera, &fell_back);
          t.push_back(ms(t0, Clock::now()));
          fell += fell_back;
          found += static_cast<int>(d.size());
          of += static_cast<int>(tracker->fullFrameDetector().detect(image, cv::Rect(), &camera).size());
        }
        const std::string label =
            coarse == 0.0 ? "d2 only" : "d" + std::to_string(static_cast<int>(coarse)) + ", then d2";
        std::printf("| %d tags | %s | %.2f / %.2f / %.2f | %d / %d | %d of %zu |\n", n, label.c_str(),
                    percentile(t, 0.5), percentile(t, 0.95), *std::max_element(t.begin(), t.end()), found, of, fell,
                    images[n].size());
      }
    }
  }

  // Map load time.
  {
    const TagMap map = paddedMap(scenes[6], 587);
    if (!saveTagMap(map_out, map, &error))
    {
      std::cerr << "cannot write " << map_out << ": " << error << "\n";
      return 2;
    }
    std::vector<double> t;
    std::size_t n_tags = 0;
    for (int i = 0; i < 10; ++i)
    {
      const auto t0 = Clock::now();
      TagMap m;
      const bool ok = loadTagMap(map_out, &m, &error);
      t.push_back(ms(t0, Clock::now()));
      n_tags = ok ? m.tags.size() : 0;
    }
    std::printf("\nMap load (tagloc::loadTagMap, %zu tags, %zu edges, %s): p50 %.1f ms, max %.1f ms (10 loads)\n",
                n_tags, map.edges.size(), map_out.c_str(), percentile(t, 0.5), *std::max_element(t.begin(), t.end()));
  }
  std::printf(
      "Renderer (tagloc::sim::Renderer, 1280x720 still views, no motion blur, 32x edge supersampling): "
      "%.2f frames/s (%d frames)\n",
      rendered / render_s, rendered);
  return 0;
}
