/**
 * @file bench_ros.cpp
 * @brief tagloc_bench_ros: what a vehicle pays for the localisation nodelet over ROS, measured from outside.
 *
 *   tagloc_bench_ros --pid PID [--seconds S] [--idle S] [--rates 30,60] [--tags 1,3,6] [--map-dir DIR] [--far]
 *                    [--latency-csv FILE]
 *
 * PID is the process that started the nodelet (roslaunch of localisation.launch): the CPU time of it and all its
 * descendants (every thread; /proc/<pid>/stat utime + stime) is read before and after each run. This process renders
 * 1280x720 lab frames (the benchmark scenes of bench_scenes.h: 1, 3 or 6 tags on the south wall, a slowly swaying
 * camera), writes each scene's truth map into DIR and switches the nodelet to it (~map_path + ~reload_map), then
 * publishes the frames as mono8 /camera/image_raw + /camera/camera_info at each rate for S seconds, stamped with the
 * wall clock at publication. It subscribes to /tagloc_localisation/pose: latency = arrival - stamp (the same clock).
 * Per run: CPU ms per frame (the whole tree), latency p50/p95/max, frames without a pose. A 1 s warm-up before each
 * run (the map was just loaded: the first pose comes from a full-frame search) is reported on its own: the
 * frames until the first pose and that pose's latency. Before any image: the tree's idle CPU per second. In the same
 * run, in this process: the full-frame detector (quad_decimate 2) on the same frames and the nodelet's per-frame work
 * done in-process (tagloc::TagTracker windows + tag poses + tagloc::Localiser), for the ratios. --latency-csv writes
 * every published frame of the rows (tags, rate, frame index in the row, seconds since the row's first frame, latency
 * ms or -1 without a pose), to see when the slowest frames come.
 * With --far: the far-tag scene (12 tags of 40 down to 20 px; the map holds tags 0-3 only, the other 8 are found
 * only by the background full-frame search): the time from the first frame to each tag's first appearance in
 * /tagloc_localisation/detections. Reports only; asserts nothing.
 */
#include <dirent.h>
#include <geometry_msgs/PoseWithCovarianceStamped.h>
#include <ros/ros.h>
#include <sensor_msgs/CameraInfo.h>
#include <sensor_msgs/Image.h>
#include <std_srvs/Trigger.h>
#include <tagloc_msgs/TagDetectionArray.h>
#include <unistd.h>

#include <algorithm>
#include <boost/make_shared.hpp>
#include <chrono>
#include <cstdio>
#include <fstream>
#include <map>
#include <mutex>
#include <numeric>
#include <set>
#include <string>
#include <thread>
#include <vector>

#include "bench_scenes.h"
#include "proc_cpu.h"
#include "sim_messages.h"
#include "tagloc_bringup/renderer.h"
#include "tagloc_localisation/fused_pose.h"
#include "tagloc_localisation/se3.h"
#include "tagloc_localisation/tag_pose.h"
#include "tagloc_localisation/tag_tracker.h"

using namespace tagloc;
using tagloc::bench::treeCpuSeconds;
using Clock = std::chrono::steady_clock;

namespace
{
double percentile(std::vector<double> v, double p)
{
  if (v.empty())
  {
    return 0.0;
  }
  std::sort(v.begin(), v.end());
  return v[static_cast<std::size_t>(p * (v.size() - 1) + 0.5)];
}

struct Probe
{
  std::mutex mutex;
  std::map<ros::Time, double> pose_arrival;  ///< wall s, by stamp
  std::map<int, double> first_seen;          ///< tag id -> wall s of the first ~detections holding it
  void onPose(const geometry_msgs::PoseWithCovarianceStampedConstPtr& m)
  {
    const double now = ros::WallTime::now().toSec();
    std::lock_guard<std::mutex> lock(mutex);
    pose_arrival.emplace(m->header.stamp, now);
  }
  void onDetections(const tagloc_msgs::TagDetectionArrayConstPtr& m)
  {
    const double now = ros::WallTime::now().toSec();
    std::lock_guard<std::mutex> lock(mutex);
    for (const auto& d : m->detections)
    {
      first_seen.emplace(d.id, now);
    }
  }
};

struct Rendered
{
  sim::Scene scene;
  std::vector<cv::Mat> frames;
  std::string map_path;
};

bool switchMap(ros::NodeHandle& nh, const std::string& path)
{
  nh.setParam("/tagloc_localisation/map_path", path);
  std_srvs::Trigger srv;
  if (!ros::service::waitForService("/tagloc_localisation/reload_map", ros::Duration(30.0)) ||
      !ros::service::call("/tagloc_localisation/reload_map", srv) || !srv.response.success)
  {
    std::fprintf(stderr, "reload_map %s failed: %s\n", path.c_str(), srv.response.message.c_str());
    return false;
  }
  return true;
}

/// Publishes `count` frames of the loop at `rate` Hz from now, continuing it at *seq; returns the stamps (wall clock
/// at publication).
std::vector<ros::Time> publishFrames(const Rendered& r, const sensor_msgs::CameraInfo& info, ros::Publisher& image_pub,
                                     ros::Publisher& info_pub, double rate, int count, unsigned* seq)
{
  std::vector<ros::Time> stamps;
  const auto start = Clock::now();
  for (int k = 0; k < count && ros::ok(); ++k)
  {
    std::this_thread::sleep_until(start + std::chrono::microseconds(static_cast<long>(1e6 * k / rate)));
    // by the running sequence number, so that a call continues the loop where the last one left it (a jump back to
    // the loop's first frame is a jump of the camera: an acquisition)
    const cv::Mat& img = r.frames[static_cast<std::size_t>(*seq) % r.frames.size()];
    const sensor_msgs::ImagePtr image = boost::make_shared<sensor_msgs::Image>();
    image->header.frame_id = sim::kCameraFrame;
    image->header.seq = (*seq)++;
    image->height = static_cast<uint32_t>(img.rows);
    image->width = static_cast<uint32_t>(img.cols);
    image->encoding = "mono8";
    image->step = static_cast<uint32_t>(img.cols);
    image->data.assign(img.datastart, img.dataend);
    const sensor_msgs::CameraInfoPtr ci = boost::make_shared<sensor_msgs::CameraInfo>(info);
    const ros::WallTime now = ros::WallTime::now();
    image->header.stamp = ros::Time(now.sec, now.nsec);
    ci->header = image->header;
    info_pub.publish(ci);
    image_pub.publish(image);
    stamps.push_back(image->header.stamp);
  }
  return stamps;
}

/// The nodelet's per-frame work in this process (TagTracker windows + tag poses + Localiser, as the callback) and
/// the full-frame detector alone, on the same frames: ms p50.
void inProcess(const Rendered& r, double* track_p50, double* track_p95, double* full_p50)
{
  std::string error;
  auto tracker = TagTracker::create(DetectorParams(), TagTrackerParams(), &error);
  auto full = Detector::create(DetectorParams(), &error);
  const TagMap map = r.scene.truthMap();
  tracker->setMap(map);
  Localiser localiser;
  const CameraModel camera = r.scene.camera();
  std::vector<double> track, ff;
  double stamp = 100.0;
  for (int pass = 0; pass < 2; ++pass)
  {
    for (const cv::Mat& img : r.frames)
    {
      stamp += 1.0 / 60.0;
      const auto t0 = Clock::now();
      const TrackedFrame tf = tracker->track(img, camera, stamp);
      std::vector<TagObservation> obs;
      for (const Detection& d : tf.detections)
      {
        if (auto o = estimateTagPose(d, map.tags.at(d.id).size, camera))
        {
          obs.push_back(*o);
        }
      }
      const PoseEstimate e = localiser.estimate(obs, map, camera, r.scene.T_base_cam, stamp);
      if (tf.needs_search)
      {
        // as the search thread would: the full frame's tags give the first pose (not timed here)
        std::vector<TagObservation> o2;
        for (const Detection& d : full->detect(img, cv::Rect(), &camera))
        {
          if (auto o = estimateTagPose(d, map.tags.at(d.id).size, camera))
          {
            o2.push_back(*o);
          }
        }
        const PoseEstimate e2 = localiser.estimate(o2, map, camera, r.scene.T_base_cam, stamp);
        if (e2.valid)
        {
          tracker->update(e2.T_world_cam, stamp);
        }
        continue;
      }
      if (e.valid)
      {
        tracker->update(e.T_world_cam, stamp);
      }
      track.push_back(std::chrono::duration<double, std::milli>(Clock::now() - t0).count());
    }
  }
  for (std::size_t k = 0; k < std::min<std::size_t>(20, r.frames.size()); ++k)
  {
    const auto t0 = Clock::now();
    full->detect(r.frames[k], cv::Rect(), &camera);
    ff.push_back(std::chrono::duration<double, std::milli>(Clock::now() - t0).count());
  }
  *track_p50 = percentile(track, 0.5);
  *track_p95 = percentile(track, 0.95);
  *full_p50 = percentile(ff, 0.5);
}
}  // namespace

int main(int argc, char** argv)
{
  ros::init(argc, argv, "tagloc_bench_ros", ros::init_options::AnonymousName);
  int pid = 0, frames = 120;
  double seconds = 10.0, idle = 10.0;
  std::vector<int> rates = {30, 60}, tag_counts = {1, 3, 6};
  std::string map_dir = "/tmp";
  bool far = false;
  std::string latency_csv;
  for (int i = 1; i < argc; ++i)
  {
    const std::string a = argv[i];
    const bool has = i + 1 < argc;
    if (a == "--pid" && has)
      pid = std::atoi(argv[++i]);
    else if (a == "--seconds" && has)
      seconds = std::atof(argv[++i]);
    else if (a == "--idle" && has)
      idle = std::atof(argv[++i]);
    else if (a == "--rates" && has)
      rates = bench::parseList(argv[++i]);
    else if (a == "--tags" && has)
      tag_counts = bench::parseList(argv[++i]);
    else if (a == "--map-dir" && has)
      map_dir = argv[++i];
    else if (a == "--far")
      far = true;
    else if (a == "--latency-csv" && has)
      latency_csv = argv[++i];
    else
    {
      std::fprintf(stderr,
                   "usage: tagloc_bench_ros --pid PID [--seconds S] [--idle S] [--rates 30,60] [--tags 1,3,6] "
                   "[--map-dir DIR] [--far] [--latency-csv FILE]\n");
      return 2;
    }
  }
  if (pid <= 0)
  {
    std::fprintf(stderr, "--pid of the launch is required\n");
    return 2;
  }
  sim::Scene lab;
  std::string error;
  if (!sim::loadScene(sim::resolveScenePath("lab"), &lab, &error))
  {
    std::fprintf(stderr, "%s\n", error.c_str());
    return 2;
  }
  lab.effects.motion_blur = false;
  const sensor_msgs::CameraInfo info = sim::cameraInfoOf(lab);

  ros::NodeHandle nh;
  ros::Publisher image_pub = nh.advertise<sensor_msgs::Image>("/camera/image_raw", 5);
  ros::Publisher info_pub = nh.advertise<sensor_msgs::CameraInfo>("/camera/camera_info", 5);
  Probe probe;
  ros::Subscriber pose_sub =
      nh.subscribe("/tagloc_localisation/pose", 1000, &Probe::onPose, &probe, ros::TransportHints().tcpNoDelay());
  ros::Subscriber det_sub = nh.subscribe("/tagloc_localisation/detections", 1000, &Probe::onDetections, &probe,
                                         ros::TransportHints().tcpNoDelay());
  ros::AsyncSpinner spinner(2);
  spinner.start();

  // Render every scene first (not while measuring).
  std::map<int, Rendered> scenes;
  for (int n : (far ? std::vector<int>{12} : tag_counts))
  {
    Rendered& r = scenes[n];
    r.scene = far ? bench::farScene(lab, n, lab.camera().fx()) : bench::benchScene(lab, n);
    sim::Renderer renderer(r.scene);
    for (int k = 0; k < frames; ++k)
    {
      r.frames.push_back(renderer.render(bench::cameraPose(k, frames), 4000u + 100u * n + k));
    }
    TagMap map = r.scene.truthMap();
    if (far)
    {
      for (int id = 4; id < n; ++id)
      {
        map.tags.erase(id);  // found only by the background full-frame search
      }
      map.edges.clear();
    }
    r.map_path = map_dir + "/bench_ros_map_" + std::to_string(n) + (far ? "_far" : "") + ".yaml";
    if (!saveTagMap(r.map_path, map, &error))
    {
      std::fprintf(stderr, "cannot write %s: %s\n", r.map_path.c_str(), error.c_str());
      return 2;
    }
  }
  while (ros::ok() && (image_pub.getNumSubscribers() == 0 || info_pub.getNumSubscribers() == 0))
  {
    ros::WallDuration(0.1).sleep();
  }
  if (!switchMap(nh, scenes.begin()->second.map_path))
  {
    return 1;
  }
  ros::WallDuration(2.0).sleep();
  const std::vector<int> tree = tagloc::bench::treePids(pid);
  std::map<int, tagloc::bench::RunAccount> before;
  for (int p : tree)
  {
    before[p] = tagloc::bench::processRunAccount(p);
  }
  const double c0 = treeCpuSeconds(pid);
  ros::WallDuration(idle).sleep();
  const double idle_ms_per_s = 1000.0 * (treeCpuSeconds(pid) - c0) / idle;
  std::printf("idle (no images, map loaded): %.2f CPU-ms/s over %.0f s (process tree of pid %d)\n", idle_ms_per_s, idle,
              pid);
  // the same by process, from the scheduler's run time (exact, where the figure above counts 10 ms ticks)
  double run_total = 0.0;
  std::string by_process;
  for (int p : tree)
  {
    const tagloc::bench::RunAccount after = tagloc::bench::processRunAccount(p);
    const double ms_per_s = 1000.0 * (after.run_seconds - before[p].run_seconds) / idle;
    run_total += ms_per_s;
    char line[160];
    std::snprintf(line, sizeof line, "  %s: %.2f CPU-ms/s, %.0f wakeups/s\n", tagloc::bench::processName(p).c_str(),
                  ms_per_s, static_cast<double>(after.wakeups - before[p].wakeups) / idle);
    by_process += line;
  }
  std::printf("idle by process (scheduler run time): %.2f CPU-ms/s in all\n%s\n", run_total, by_process.c_str());
  unsigned seq = 0;

  if (far)
  {
    Rendered& r = scenes.begin()->second;
    {
      std::lock_guard<std::mutex> lock(probe.mutex);
      probe.first_seen.clear();
    }
    const double t0 = ros::WallTime::now().toSec();
    const double rate = rates.front();
    publishFrames(r, info, image_pub, info_pub, rate, static_cast<int>(3 * rate), &seq);
    ros::WallDuration(0.5).sleep();
    std::lock_guard<std::mutex> lock(probe.mutex);
    std::printf("far-tag scene at %d Hz, 3 s (map: tags 0-3; tags 4-11 only by the background search):\n",
                rates.front());
    int within = 0;
    for (int id = 0; id < 12; ++id)
    {
      const auto it = probe.first_seen.find(id);
      const double t = it == probe.first_seen.end() ? -1.0 : it->second - t0;
      within += t >= 0.0 && t <= 1.0;
      std::printf("  tag %2d (%2.0f px, %s): first detected after %s\n", id, bench::farTagPixels(id, 12),
                  id < 4 ? "map" : "not in map",
                  t < 0 ? "never" : (std::to_string(static_cast<int>(1000 * t)) + " ms").c_str());
    }
    std::printf("  found within 1 s: %d of 12\n", within);
    spinner.stop();
    return 0;
  }

  std::ofstream csv;
  if (!latency_csv.empty())
  {
    csv.open(latency_csv);
    if (!csv)
    {
      std::fprintf(stderr, "cannot write %s\n", latency_csv.c_str());
      return 2;
    }
    csv << "tags,rate,frame,t_s,latency_ms\n";
  }
  std::printf(
      "| tags | rate | frames | CPU ms/frame (tree) | latency p50 / p95 / max ms | without pose | first pose: frame, "
      "latency ms | in-process track p50 / p95 ms | full frame d2 ms | CPU / full frame |\n"
      "|---|---|---|---|---|---|---|---|---|---|\n");
  for (auto& [n, r] : scenes)
  {
    double track_p50 = 0, track_p95 = 0, full_p50 = 0;
    inProcess(r, &track_p50, &track_p95, &full_p50);
    if (!switchMap(nh, r.map_path))
    {
      return 1;
    }
    for (int rate : rates)
    {
      // Warm-up (after the map load nothing is tracked: the first pose comes from a full-frame search).
      {
        std::lock_guard<std::mutex> lock(probe.mutex);
        probe.pose_arrival.clear();
      }
      // The row follows the warm-up without a pause, as a camera's frames do: a pause longer than the tracker's
      // max_prediction_age, or one its prediction cannot bridge, would make the row's first frame an acquisition.
      const std::vector<ros::Time> warm = publishFrames(r, info, image_pub, info_pub, rate, rate, &seq);
      const double c1 = treeCpuSeconds(pid);
      const std::vector<ros::Time> stamps =
          publishFrames(r, info, image_pub, info_pub, rate, static_cast<int>(seconds * rate), &seq);
      ros::WallDuration(0.3).sleep();  // the last poses
      const double cpu = treeCpuSeconds(pid) - c1;
      int first = -1;
      double first_latency = 0.0;
      std::vector<double> latency;
      int missing = 0;
      {
        std::lock_guard<std::mutex> lock(probe.mutex);
        for (std::size_t k = 0; k < warm.size() && first < 0; ++k)
        {
          const auto it = probe.pose_arrival.find(warm[k]);
          if (it != probe.pose_arrival.end())
          {
            first = static_cast<int>(k);
            first_latency = 1000.0 * (it->second - warm[k].toSec());
          }
        }
        for (std::size_t k = 0; k < stamps.size(); ++k)
        {
          const ros::Time& s = stamps[k];
          const auto it = probe.pose_arrival.find(s);
          const double ms = it == probe.pose_arrival.end() ? -1.0 : 1000.0 * (it->second - s.toSec());
          if (ms < 0.0)
          {
            ++missing;
          }
          else
          {
            latency.push_back(ms);
          }
          if (csv.is_open())
          {
            csv << n << "," << rate << "," << k << "," << (s - stamps.front()).toSec() << "," << ms << "\n";
          }
        }
      }
      const double cpu_per_frame = 1000.0 * cpu / std::max<std::size_t>(1, stamps.size());
      std::printf("| %d | %d Hz | %zu | %.2f | %.2f / %.2f / %.2f | %d | %d, %.1f | %.2f / %.2f | %.2f | %.3f |\n", n,
                  rate, stamps.size(), cpu_per_frame, percentile(latency, 0.5), percentile(latency, 0.95),
                  latency.empty() ? 0.0 : *std::max_element(latency.begin(), latency.end()), missing, first,
                  first_latency, track_p50, track_p95, full_p50, cpu_per_frame / full_p50);
      std::fflush(stdout);
    }
  }
  spinner.stop();
  return 0;
}
