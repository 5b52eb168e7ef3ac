/**
 * tagloc_sim_camera: live synthetic camera. Renders a scene's registration or localisation sequence and publishes
 * the same topics as the bags (/camera/image_raw, /camera/camera_info, /ground_truth/base_pose,
 * /ground_truth/base_pose_scene, /ground_truth/detections, and /sim/pair_in_view for registration) in scaled real
 * time, for users without a bag.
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
 * Frames that cannot be rendered in time are skipped (the stamps stay on the frame grid).
 */
#include <ros/ros.h>

#include <chrono>
#include <memory>
#include <string>

#include "sim_messages.h"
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
  bool loop = true, publish_clock = false;
  pnh.param<std::string>("scene", scene_name, "lab");
  pnh.param<std::string>("sequence", sequence, "localisation");
  pnh.param("rate", rate, 0.0);
  pnh.param("time_scale", time_scale, 1.0);
  pnh.param("loop", loop, true);
  pnh.param("publish_clock", publish_clock, false);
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
  unsigned seq = 0, skipped = 0, pass = 0;
  auto wall0 = std::chrono::steady_clock::now();
  unsigned k = 0;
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
      wall0 = std::chrono::steady_clock::now();
    }
    // wait for the frame's wall time; skip frames that are already late
    const double due = k / rate / time_scale;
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
    const double sim_stamp =
        scene.start_time + (reg ? 0.0 : kLocalisationStartOffset) + pass * (traj->duration() + 1.0 / rate) + t;
    const double stamp = publish_clock ? sim_stamp : ros::Time::now().toSec();
    if (publish_clock)
    {
      rosgraph_msgs::Clock c;
      c.clock = ros::Time(sim_stamp);
      pub_clock.publish(c);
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
  return 0;
}
