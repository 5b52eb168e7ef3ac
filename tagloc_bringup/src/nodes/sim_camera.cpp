/**
 * tagloc_sim_camera: live synthetic camera. Renders a scene's registration or localisation sequence and publishes
 * the same topics as the bags (/camera/image_raw, /camera/camera_info, /ground_truth/base_pose,
 * /ground_truth/base_pose_scene, /ground_truth/detections, and /sim/pair_in_view for registration) in scaled real
 * time, for users without a bag; with ~sensors also the simulated IMU and pressure sensor (/imu/data,
 * /ground_truth/imu, /pressure at the scene's rates, from a thread of their own).
 *
 * Parameters (private):
 *   ~scene (string, "lab")               bundled scene name or path of a scene YAML
 *   ~sequence (string, "localisation")   registration | localisation
 *   ~rate (double, 0 = the scene's camera fps)  frames per second of sequence time
 *   ~time_scale (double, 1.0)            sequence seconds per wall second (0.25 = four times slower than real time)
 *   ~loop (bool, true)                   start again at the end; false: shut down at the end
 *   ~publish_clock (bool, false)         publish /clock with the bags' stamps (start_time [+ 1000 s for localisation]
 *                                        + t) and stamp with them
 *                                        (set /use_sim_time true for the consumers); false: stamps are ros::Time::now()
 *   ~sensors (bool, true)                publish the IMU and the pressure sensor (with ~publish_clock, /clock then
 *                                        also ticks at every IMU sample)
 * Frames that cannot be rendered in time are skipped (the stamps stay on the frame grid).
 */
#include <ros/ros.h>

#include <atomic>
#include <chrono>
#include <memory>
#include <mutex>
#include <string>
#include <thread>

#include "sim_messages.h"
#include "tagloc_bringup/inertial.h"
#include "tagloc_bringup/renderer.h"
#include "tagloc_bringup/scene.h"
#include "tagloc_bringup/trajectory.h"

using namespace tagloc;
using namespace tagloc::sim;

int main(int argc, char** argv)
{
  ros::init(argc, argv, "tagloc_sim_camera");
  ros::NodeHandle nh, pnh("~");
  std::string scene_name, sequence;
  double rate = 0.0, time_scale = 1.0;
  bool loop = true, publish_clock = false, sensors = true;
  pnh.param<std::string>("scene", scene_name, "lab");
  pnh.param<std::string>("sequence", sequence, "localisation");
  pnh.param("rate", rate, 0.0);
  pnh.param("time_scale", time_scale, 1.0);
  pnh.param("loop", loop, true);
  pnh.param("publish_clock", publish_clock, false);
  pnh.param("sensors", sensors, true);
  if (sequence != "registration" && sequence != "localisation")
  {
    ROS_FATAL("tagloc_sim_camera: ~sequence must be registration or localisation, got '%s'", sequence.c_str());
    return 1;
  }
  if (!(rate >= 0.0) || !(time_scale > 0.0))
  {
    ROS_FATAL("tagloc_sim_camera: ~rate must be >= 0 and ~time_scale > 0 (got %g, %g)", rate, time_scale);
    return 1;
  }
  Scene scene;
  std::string error;
  if (!loadScene(resolveScenePath(scene_name), &scene, &error))
  {
    ROS_FATAL("tagloc_sim_camera: %s", error.c_str());
    return 1;
  }
  std::unique_ptr<Trajectory> traj;
  const RegistrationSequence* reg = nullptr;
  if (sequence == "registration")
  {
    auto r = RegistrationSequence::create(scene, &error);
    if (r)
    {
      auto owned = std::make_unique<RegistrationSequence>(*r);
      reg = owned.get();
      traj = std::move(owned);
    }
  }
  else
  {
    auto l = LocalisationPath::create(scene, &error);
    if (l)
    {
      traj = std::make_unique<LocalisationPath>(*l);
    }
  }
  if (!traj)
  {
    ROS_FATAL("tagloc_sim_camera: %s", error.c_str());
    return 1;
  }
  if (rate <= 0.0)
  {
    rate = scene.fps;
  }
  ros::Publisher pub_image = nh.advertise<sensor_msgs::Image>(kTopicImage, 2);
  ros::Publisher pub_info = nh.advertise<sensor_msgs::CameraInfo>(kTopicCameraInfo, 2);
  ros::Publisher pub_pose = nh.advertise<geometry_msgs::PoseStamped>(kTopicBasePose, 10);
  ros::Publisher pub_pose_scene = nh.advertise<geometry_msgs::PoseStamped>(kTopicBasePoseScene, 10);
  ros::Publisher pub_truth = nh.advertise<tagloc_msgs::TagDetectionArray>(kTopicTruthDetections, 10);
  ros::Publisher pub_pair;
  if (reg)
  {
    pub_pair = nh.advertise<tagloc_msgs::PairInView>(kTopicPairInView, 10);
  }
  ros::Publisher pub_clock;
  if (publish_clock)
  {
    pub_clock = nh.advertise<rosgraph_msgs::Clock>(kTopicClock, 10);
  }
  ROS_INFO("tagloc_sim_camera: scene %s, %s sequence (%.1f s) at %.1f Hz, time scale %.2f; setting up the renderer",
           scene.name.c_str(), sequence.c_str(), traj->duration(), rate, time_scale);
  Renderer renderer(scene);
  const sensor_msgs::CameraInfo info = cameraInfoOf(scene);
  const unsigned frames_per_pass = static_cast<unsigned>(std::floor(traj->duration() * rate + 1e-9)) + 1;
  const double pass_length = traj->duration() + 1.0 / rate;  // s of sequence time between two passes' starts
  const double sequence_start = scene.start_time + (reg ? 0.0 : kLocalisationStartOffset);
  unsigned seq = 0, skipped = 0, pass = 0;
  auto wall0 = std::chrono::steady_clock::now();
  unsigned k = 0;

  // /clock from two threads: only forward.
  std::mutex clock_mutex;
  double last_clock = -1.0;
  auto publishClock = [&](double sim_stamp)
  {
    std::lock_guard<std::mutex> lock(clock_mutex);
    if (sim_stamp > last_clock)
    {
      rosgraph_msgs::Clock c;
      c.clock = ros::Time(sim_stamp);
      pub_clock.publish(c);
      last_clock = sim_stamp;
    }
  };

  // The vehicle's sensors: each pass's samples (sequence time 0 .. the next pass) published on their wall schedule,
  // on the same time line as the frames (pass p starts p * pass_length / time_scale after the start).
  std::atomic<bool> stop{false};
  std::thread sensor_thread;
  if (sensors)
  {
    ros::Publisher pub_imu = nh.advertise<sensor_msgs::Imu>(kTopicImu, 50);
    ros::Publisher pub_imu_truth = nh.advertise<sensor_msgs::Imu>(kTopicImuTruth, 50);
    ros::Publisher pub_pressure = nh.advertise<sensor_msgs::FluidPressure>(kTopicPressure, 10);
    sensor_thread = std::thread(
        [&, pub_imu, pub_imu_truth, pub_pressure]() mutable
        {
          const auto start = wall0;
          unsigned imu_seq = 0, pressure_seq = 0;
          for (unsigned p = 0; !stop && ros::ok() && (loop || p == 0); ++p)
          {
            const double offset = sequence_start + p * pass_length;
            const InertialSequence in = simulateInertial(scene, *traj, offset, 0.0, pass_length - 1e-9,
                                                         2u * scene.seed + (reg ? 0u : 1u) + 2u * p);
            std::size_t i = 0, j = 0;
            while (!stop && ros::ok() && (i < in.imu.size() || j < in.pressure.size()))
            {
              const bool imu_next = i < in.imu.size() && (j >= in.pressure.size() || in.imu[i].t <= in.pressure[j].t);
              const double t = imu_next ? in.imu[i].t : in.pressure[j].t;
              const auto due = start + std::chrono::duration_cast<std::chrono::steady_clock::duration>(
                                           std::chrono::duration<double>((p * pass_length + t) / time_scale));
              std::this_thread::sleep_until(due);
              const double stamp = publish_clock ? offset + t : ros::Time::now().toSec();
              if (publish_clock && imu_next)
              {
                publishClock(stamp);
              }
              if (imu_next)
              {
                ImuSample sample = in.imu[i];
                ImuTruth truth = in.imu_truth[i];
                sample.stamp = truth.stamp = stamp;
                pub_imu.publish(imuMessage(sample, in.covariances, imu_seq));
                pub_imu_truth.publish(imuTruthMessage(truth, imu_seq++));
                ++i;
              }
              else
              {
                PressureSample sample = in.pressure[j++];
                sample.stamp = stamp;
                pub_pressure.publish(pressureMessage(sample, in.covariances, pressure_seq++));
              }
            }
          }
        });
  }
  while (ros::ok())
  {
    if (k >= frames_per_pass)
    {
      if (!loop)
      {
        ROS_INFO("tagloc_sim_camera: end of the sequence (%u frames published, %u skipped)", seq, skipped);
        break;
      }
      k = 0;
      ++pass;
    }
    // wait for the frame's wall time; skip frames that are already late
    const double due = (pass * pass_length + k / rate) / time_scale;
    const double now = std::chrono::duration<double>(std::chrono::steady_clock::now() - wall0).count();
    if (now > due + 1.0 / rate / time_scale && k + 1 < frames_per_pass)
    {
      ++k;
      ++skipped;
      continue;
    }
    if (now < due)
    {
      ros::WallDuration(due - now).sleep();
    }
    const double t = k / rate;
    const double sim_stamp = sequence_start + pass * pass_length + t;
    const double stamp = publish_clock ? sim_stamp : ros::Time::now().toSec();
    if (publish_clock)
    {
      publishClock(sim_stamp);
    }
    const auto poses = exposurePoses(*traj, t, scene.exposure, renderer.camera(), scene.effects.motion_blur);
    const cv::Mat image = renderer.render(poses, 1000000ull * pass + k + (reg ? 0 : 500000));
    const Eigen::Isometry3d T_scene_cam = traj->cameraPose(t);
    const auto views = tagViews(scene, renderer.camera(), T_scene_cam);
    const PairState pair = reg ? reg->pairAt(t) : PairState();
    const FrameMessages m = frameMessages(scene, info, image, stamp, seq++, T_scene_cam, views, pair);
    pub_info.publish(m.camera_info);
    pub_image.publish(m.image);
    pub_pose.publish(m.base_pose);
    pub_pose_scene.publish(m.base_pose_scene);
    pub_truth.publish(m.truth_detections);
    if (reg)
    {
      pub_pair.publish(m.pair);
    }
    ++k;
  }
  stop = true;
  if (sensor_thread.joinable())
  {
    sensor_thread.join();
  }
  return 0;
}
