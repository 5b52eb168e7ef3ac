/**
 * tagloc_make_bags: writes the synthetic sequences of a scene as rosbags, plus the ground-truth map.
 *
 *   tagloc_make_bags --scene lab --out DIR [--fps N | --full-rate] [--seconds S] [--only registration|localisation]
 *                    [--compression none|lz4|bz2] [--move-tag ID DX DY DZ] [--adversarial N [--first-seed S]]
 *
 * Files: DIR/<scene>_registration.bag, DIR/<scene>_localisation.bag, DIR/<scene>_truth_map.yaml (tagloc_map/1, world
 * frame = the reference tag's frame), DIR/<scene>_scene.yaml (copy of the scene). Frame rates default to the scene's
 * fixtures (small test bags); --full-rate uses the camera's fps. --move-tag renders tag ID displaced by (DX, DY, DZ) m
 * in the scene frame while the truth map stays the original one (a moved tag; files <scene>_moved<ID>_*).
 * --adversarial N replaces the localisation path with the seeded adversarial episodes of seeds S .. S + N - 1
 * (tagloc_bringup/adversarial.h; files <scene>_adversarial_*, localisation only).
 * Every bag also carries the simulated IMU (/imu/data, /ground_truth/imu) and pressure sensor (/pressure) of the
 * scene's `imu`, `water` and `pressure` blocks (tagloc_bringup/inertial.h) over the images' span, in time order.
 * No ROS master is needed.
 */
#include <ros/time.h>
#include <rosbag/bag.h>

#include <sys/stat.h>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <iostream>
#include <string>

#include "sim_messages.h"
#include "tagloc_bringup/adversarial.h"
#include "tagloc_bringup/inertial.h"
#include "tagloc_bringup/renderer.h"
#include "tagloc_bringup/scene.h"
#include "tagloc_bringup/trajectory.h"
#include "tagloc_localisation/tag_map.h"

using namespace tagloc;
using namespace tagloc::sim;

namespace
{
void usage()
{
  std::cerr << "usage: tagloc_make_bags --scene NAME|FILE.yaml --out DIR [--fps N | --full-rate] [--seconds S]\n"
               "                        [--only registration|localisation] [--compression none|lz4|bz2]\n"
               "                        [--move-tag ID DX DY DZ] [--adversarial N [--first-seed S]]\n"
               "  bundled scenes: lab, tank, netpen_frame (in "
            << bundledScenesDir() << ")\n";
}

struct Stats
{
  unsigned frames = 0;
  unsigned by_count[3] = {0, 0, 0};  // frames with 0, 1, >= 2 tags fully visible
  unsigned settled = 0;
  double render_s = 0.0;
  std::size_t imu = 0, pressure = 0;  // samples written
};

bool writeSequence(const Scene& scene, Renderer& renderer, const Trajectory& traj, const RegistrationSequence* reg,
                   double fps, double seconds, const std::string& path, rosbag::compression::CompressionType comp,
                   std::uint64_t seed_offset, double start_offset, unsigned inertial_seed, Stats* stats)
{
  rosbag::Bag bag;
  try
  {
    bag.open(path, rosbag::bagmode::Write);
    bag.setCompression(comp);
    bag.setChunkThreshold(8 * 1024 * 1024);
  }
  catch (const rosbag::BagException& e)
  {
    std::cerr << "tagloc_make_bags: cannot write " << path << ": " << e.what() << "\n";
    return false;
  }
  const CameraModel& camera = renderer.camera();
  const sensor_msgs::CameraInfo info = cameraInfoOf(scene);
  const double duration = seconds > 0.0 ? std::min(seconds, traj.duration()) : traj.duration();
  const unsigned n = static_cast<unsigned>(std::floor(duration * fps + 1e-9)) + 1;
  // The vehicle's IMU and pressure sensor over the images' span (from kInertialLeadIn before the first image),
  // written in time order between the frames (a sample at a frame's stamp before that frame).
  const InertialSequence inertial =
      simulateInertialForImages(scene, traj, scene.start_time + start_offset, duration, inertial_seed);
  std::size_t next_imu = 0, next_pressure = 0;
  auto writeInertialUntil = [&](double t_limit)
  {
    while (true)
    {
      const bool imu_left = next_imu < inertial.imu.size() && inertial.imu[next_imu].t <= t_limit;
      const bool pressure_left =
          next_pressure < inertial.pressure.size() && inertial.pressure[next_pressure].t <= t_limit;
      if (!imu_left && !pressure_left)
      {
        return;
      }
      if (imu_left && (!pressure_left || inertial.imu[next_imu].t <= inertial.pressure[next_pressure].t))
      {
        const unsigned seq = static_cast<unsigned>(next_imu);
        const ros::Time time(inertial.imu[next_imu].stamp);
        bag.write(kTopicImu, time, imuMessage(inertial.imu[next_imu], inertial.covariances, seq));
        bag.write(kTopicImuTruth, time, imuTruthMessage(inertial.imu_truth[next_imu], seq));
        ++next_imu;
      }
      else
      {
        const PressureSample& p = inertial.pressure[next_pressure];
        bag.write(kTopicPressure, ros::Time(p.stamp),
                  pressureMessage(p, inertial.covariances, static_cast<unsigned>(next_pressure)));
        ++next_pressure;
      }
    }
  };
  for (unsigned k = 0; k < n; ++k)
  {
    const double t = k / fps;
    const double stamp = scene.start_time + start_offset + t;
    writeInertialUntil(t);
    const auto poses = exposurePoses(traj, t, scene.exposure, camera, scene.effects.motion_blur);
    const auto t0 = std::chrono::steady_clock::now();
    const cv::Mat image = renderer.render(poses, seed_offset + k);
    stats->render_s += std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    const Eigen::Isometry3d T_scene_cam = traj.cameraPose(t);
    const auto views = tagViews(renderer.scene(), camera, T_scene_cam);  // what the images show
    const PairState pair = reg ? reg->pairAt(t) : PairState();
    const FrameMessages m = frameMessages(scene, info, image, stamp, k, T_scene_cam, views, pair);
    const ros::Time time(stamp);
    bag.write(kTopicClock, time, m.clock);
    bag.write(kTopicCameraInfo, time, m.camera_info);
    bag.write(kTopicImage, time, m.image);
    bag.write(kTopicBasePose, time, m.base_pose);
    bag.write(kTopicBasePoseScene, time, m.base_pose_scene);
    bag.write(kTopicTruthDetections, time, m.truth_detections);
    if (reg)
    {
      bag.write(kTopicPairInView, time, m.pair);
      stats->settled += pair.settled ? 1 : 0;
    }
    stats->frames++;
    stats->by_count[std::min<std::size_t>(2, m.truth_detections.detections.size())]++;
  }
  writeInertialUntil(1e300);
  stats->imu = inertial.imu.size();
  stats->pressure = inertial.pressure.size();
  bag.close();
  return true;
}

void printInertial(const Scene& scene, const Stats& st)
{
  std::printf(
      "    with %zu IMU samples at %.0f Hz on %s (frame %s) and %s, %zu pressure samples at %.0f Hz on %s (frame %s)\n",
      st.imu, scene.imu.rate, kTopicImu, kImuFrame, kTopicImuTruth, st.pressure, scene.pressure.rate, kTopicPressure,
      kBaseFrame);
}

bool makeDir(const std::string& dir)
{
  std::string partial;
  for (std::size_t i = 0; i <= dir.size(); ++i)
  {
    if (i == dir.size() || dir[i] == '/')
    {
      if (!partial.empty())
      {
        mkdir(partial.c_str(), 0755);
      }
    }
    if (i < dir.size())
    {
      partial += dir[i];
    }
  }
  struct stat st;
  return stat(dir.c_str(), &st) == 0 && S_ISDIR(st.st_mode);
}
}  // namespace

int main(int argc, char** argv)
{
  std::string scene_arg, out, only, compression = "none";
  int move_tag = -1;
  Eigen::Vector3d move_by = Eigen::Vector3d::Zero();
  double fps = 0.0, seconds = 0.0;
  bool full_rate = false;
  AdversarialOptions adversarial;
  adversarial.count = 0;
  for (int i = 1; i < argc; ++i)
  {
    const std::string a = argv[i];
    auto value = [&](const char* name) -> std::string
    {
      if (i + 1 >= argc)
      {
        std::cerr << "tagloc_make_bags: " << name << " needs a value\n";
        usage();
        std::exit(2);
      }
      return argv[++i];
    };
    if (a == "--scene")
      scene_arg = value("--scene");
    else if (a == "--out")
      out = value("--out");
    else if (a == "--fps")
      fps = std::atof(value("--fps").c_str());
    else if (a == "--full-rate")
      full_rate = true;
    else if (a == "--seconds")
      seconds = std::atof(value("--seconds").c_str());
    else if (a == "--only")
      only = value("--only");
    else if (a == "--compression")
      compression = value("--compression");
    else if (a == "--move-tag")
    {
      move_tag = std::atoi(value("--move-tag").c_str());
      for (int k = 0; k < 3; ++k)
      {
        move_by[k] = std::atof(value("--move-tag").c_str());
      }
    }
    else if (a == "--adversarial")
      adversarial.count = static_cast<unsigned>(std::max(0, std::atoi(value("--adversarial").c_str())));
    else if (a == "--first-seed")
      adversarial.first_seed = static_cast<unsigned>(std::max(0, std::atoi(value("--first-seed").c_str())));
    else if (a == "-h" || a == "--help")
    {
      usage();
      return 0;
    }
    else
    {
      std::cerr << "tagloc_make_bags: unknown argument " << a << "\n";
      usage();
      return 2;
    }
  }
  if (scene_arg.empty() || out.empty() || (!only.empty() && only != "registration" && only != "localisation") ||
      fps < 0.0 || seconds < 0.0)
  {
    usage();
    return 2;
  }
  rosbag::compression::CompressionType comp = rosbag::compression::Uncompressed;
  if (compression == "lz4")
    comp = rosbag::compression::LZ4;
  else if (compression == "bz2")
    comp = rosbag::compression::BZ2;
  else if (compression != "none")
  {
    usage();
    return 2;
  }
  ros::Time::init();
  Scene scene;
  std::string error;
  if (!loadScene(resolveScenePath(scene_arg), &scene, &error))
  {
    std::cerr << "tagloc_make_bags: " << error << "\n";
    return 1;
  }
  if (!makeDir(out))
  {
    std::cerr << "tagloc_make_bags: cannot create the folder " << out << "\n";
    return 1;
  }
  if (adversarial.count > 0)
  {
    std::vector<AdversarialEpisode> episodes;
    if (!makeAdversarialPath(&scene, adversarial, &episodes, &error))
    {
      std::cerr << "tagloc_make_bags: " << error << "\n";
      return 1;
    }
    for (const AdversarialEpisode& e : episodes)
    {
      std::printf(
          "  episode seed %u at %.1f s: tag %d alone at %.2f m, %.1f deg; then tag %d; near %d beside grazing %d "
          "(%.0f deg, %.0f px)\n",
          e.seed, e.t_start, e.streak_tag, e.streak_distance, e.streak_angle * 180.0 / M_PI, e.second_tag, e.near_tag,
          e.grazing_tag, e.grazing_angle * 180.0 / M_PI, e.grazing_size_px);
    }
    only = "localisation";
  }
  // --move-tag: the images show the tag displaced; the truth map, the scene copy and the base-pose truth stay the
  // original scene's (a map made before the tag moved).
  Scene render_scene = scene;
  std::string suffix;
  if (move_tag >= 0)
  {
    bool found = false;
    for (auto& t : render_scene.tags)
    {
      if (t.id == move_tag)
      {
        t.T_scene_tag.translation() += move_by;
        found = true;
      }
    }
    if (!found)
    {
      std::cerr << "tagloc_make_bags: --move-tag " << move_tag << ": no such tag in " << scene.source << "\n";
      return 1;
    }
    suffix = "_moved" + std::to_string(move_tag);
  }
  if (adversarial.count > 0)
  {
    suffix += "_adversarial";
  }
  const std::string prefix = out + "/" + scene.name + suffix;
  const auto wall0 = std::chrono::steady_clock::now();
  Renderer renderer(render_scene);
  std::printf("tagloc_make_bags: scene %s (%s), %dx%d, %zu tags; renderer set up in %.2f s\n", scene.name.c_str(),
              scene.source.c_str(), scene.width, scene.height, scene.tags.size(),
              std::chrono::duration<double>(std::chrono::steady_clock::now() - wall0).count());

  if (!saveTagMap(prefix + "_truth_map.yaml", scene.truthMap(), &error))
  {
    std::cerr << "tagloc_make_bags: " << error << "\n";
    return 1;
  }
  if (!writeFileAtomically(prefix + "_scene.yaml", scene.text, &error))
  {
    std::cerr << "tagloc_make_bags: " << error << "\n";
    return 1;
  }
  std::printf("  wrote %s_truth_map.yaml and %s_scene.yaml\n", prefix.c_str(), prefix.c_str());

  if (only.empty() || only == "registration")
  {
    auto reg = RegistrationSequence::create(scene, &error);
    if (!reg)
    {
      std::cerr << "tagloc_make_bags: " << error << "\n";
      return 1;
    }
    const double rate = fps > 0 ? fps : (full_rate ? scene.fps : scene.registration_fps);
    for (std::size_t k = 0; k < reg->viewpoints().size(); ++k)
    {
      const Viewpoint& v = reg->viewpoints()[k];
      const Eigen::Vector3d p = v.T_scene_cam.translation();
      const auto d = reg->dwell(k);
      std::printf(
          "  pair %d-%d: dwell %.2f-%.2f s, camera at (%.2f, %.2f, %.2f), smaller tag %.0f px, max view "
          "angle %.0f deg\n",
          v.parent, v.child, d.first, d.second, p.x(), p.y(), p.z(), v.min_size_px, v.max_viewing_angle * 180.0 / M_PI);
    }
    Stats st;
    const std::string path = prefix + "_registration.bag";
    if (!writeSequence(scene, renderer, *reg, &*reg, rate, seconds, path, comp, 0, 0.0, 2u * scene.seed, &st))
    {
      return 1;
    }
    std::printf("  wrote %s: %u frames at %.1f Hz (%.2f s), %u settled; render %.1f ms/frame\n", path.c_str(),
                st.frames, rate, (st.frames - 1) / rate, st.settled, 1e3 * st.render_s / st.frames);
    printInertial(scene, st);
  }
  if (only.empty() || only == "localisation")
  {
    auto loc = LocalisationPath::create(scene, &error);
    if (!loc)
    {
      std::cerr << "tagloc_make_bags: " << error << "\n";
      return 1;
    }
    const double rate = fps > 0 ? fps : (full_rate ? scene.fps : scene.localisation_fps);
    Stats st;
    const std::string path = prefix + "_localisation.bag";
    if (!writeSequence(scene, renderer, *loc, nullptr, rate, seconds, path, comp, 1000000, kLocalisationStartOffset,
                       2u * scene.seed + 1u, &st))
    {
      return 1;
    }
    std::printf(
        "  wrote %s: %u frames at %.1f Hz (%.2f s); tags fully visible: 0 in %u, 1 in %u, >= 2 in %u "
        "frames; render %.1f ms/frame\n",
        path.c_str(), st.frames, rate, (st.frames - 1) / rate, st.by_count[0], st.by_count[1], st.by_count[2],
        1e3 * st.render_s / st.frames);
    printInertial(scene, st);
  }
  std::printf("tagloc_make_bags: done in %.1f s\n",
              std::chrono::duration<double>(std::chrono::steady_clock::now() - wall0).count());
  return 0;
}
