/**
 * tagloc_manager: the nodelet manager of tagloc's launch files, which also loads their nodelet in its own process and
 * publishes the vehicle's mounts as static tf: one process where `nodelet manager`, `nodelet load` and a
 * static_transform_publisher per mount were three or four. Each waiting roscpp process wakes about 40 times a second
 * (docs/PERFORMANCE.md, the idle tree); this pays that once.
 *
 *   tagloc_manager [--load NAME TYPE]... [--static-tf X Y Z YAW PITCH ROLL PARENT CHILD]... [from:=to]...
 *   (--static-tf also takes X Y Z QX QY QZ QW PARENT CHILD, as static_transform_publisher does)
 *
 * It is a nodelet manager like `nodelet manager` (services ~load_nodelet, ~unload_nodelet, ~list; parameter
 * ~num_worker_threads): other nodelets, a camera driver's, can be loaded into it as usual. The nodelets of --load are
 * loaded at start under NAME, resolved in the manager's namespace (so their private namespace is /NAME when the
 * manager is in /), each with the remappings of the command line (a launch file's <remap> of this node; a private
 * ~name is the nodelet's): those apply to these nodelets only, as `nodelet load` passes its own, not to the manager or
 * to nodelets loaded later. A nodelet
 * that fails to load, or a malformed argument, ends the process with the reason (exit status 1). Each --static-tf
 * publishes PARENT -> CHILD (metres, radians, static_transform_publisher's order: rotation Rz(yaw) Ry(pitch) Rx(roll))
 * on /tf_static, all in one latched message.
 */
#include <nodelet/loader.h>
#include <ros/callback_queue.h>
#include <ros/ros.h>
#include <tf2_ros/static_transform_broadcaster.h>

#include <Eigen/Geometry>
#include <cmath>
#include <string>
#include <vector>

#include "tagloc_localisation/ros_common.h"
#include "tagloc_localisation/se3.h"

namespace
{
struct Load
{
  std::string name, type;
};

struct StaticTf
{
  Eigen::Isometry3d T_parent_child = Eigen::Isometry3d::Identity();
  std::string parent, child;
};

/// A finite number, or false.
bool parseNumber(const std::string& s, double* out)
{
  try
  {
    std::size_t used = 0;
    *out = std::stod(s, &used);
    return used == s.size() && std::isfinite(*out);
  }
  catch (const std::exception&)
  {
    return false;
  }
}

/// A remapping argument from:=to of a launch file's <remap> (not a special __name:=... nor a private _param:=...).
bool isRemapping(const std::string& arg)
{
  const auto at = arg.find(":=");
  return at != std::string::npos && at > 0 && arg[0] != '_';
}
}  // namespace

int main(int argc, char** argv)
{
  // The remappings are the nodelets' (kept out of ros::init, which would make them the whole process's).
  std::vector<char*> ros_argv{argv[0]};
  std::vector<std::string> options;
  std::vector<std::pair<std::string, std::string>> remaps;
  for (int i = 1; i < argc; ++i)
  {
    const std::string arg = argv[i];
    if (isRemapping(arg))
    {
      const auto at = arg.find(":=");
      remaps.emplace_back(arg.substr(0, at), arg.substr(at + 2));
    }
    else if (arg.find(":=") != std::string::npos)
    {
      ros_argv.push_back(argv[i]);
    }
    else
    {
      options.push_back(arg);
    }
  }
  int ros_argc = static_cast<int>(ros_argv.size());
  ros::init(ros_argc, ros_argv.data(), "tagloc_manager");

  std::vector<Load> loads;
  std::vector<StaticTf> tfs;
  for (std::size_t i = 0; i < options.size(); ++i)
  {
    if (options[i] == "--load" && i + 2 < options.size())
    {
      loads.push_back({options[i + 1], options[i + 2]});
      i += 2;
    }
    else if (options[i] == "--static-tf")
    {
      // its values: up to the next option
      std::vector<std::string> v;
      while (i + 1 < options.size() && options[i + 1].rfind("--", 0) != 0)
      {
        v.push_back(options[++i]);
      }
      std::string joined;
      for (const std::string& s : v)
      {
        joined += (joined.empty() ? "" : " ") + s;
      }
      StaticTf t;
      const std::size_t n = v.size() == 9 ? 7 : 6;  // 9: x y z qx qy qz qw parent child
      bool ok = v.size() == 8 || v.size() == 9;
      double q[7];
      for (std::size_t k = 0; ok && k < n; ++k)
      {
        ok = parseNumber(v[k], &q[k]);
      }
      if (ok)
      {
        t.parent = v[n];
        t.child = v[n + 1];
        ok = !t.parent.empty() && !t.child.empty() && t.parent != t.child;
      }
      if (ok && n == 7)
      {
        const Eigen::Quaterniond r(q[6], q[3], q[4], q[5]);
        ok = r.norm() > 1e-6;
        t.T_parent_child.linear() = r.normalized().toRotationMatrix();
        t.T_parent_child.translation() = Eigen::Vector3d(q[0], q[1], q[2]);
      }
      else if (ok)
      {
        t.T_parent_child = tagloc::fromXyzYawPitchRoll(q[0], q[1], q[2], q[3], q[4], q[5]);
      }
      if (!ok)
      {
        ROS_FATAL(
            "tagloc_manager: --static-tf takes X Y Z YAW PITCH ROLL PARENT CHILD (metres, radians) or X Y Z QX QY "
            "QZ QW PARENT CHILD, two different frames, got '%s'",
            joined.c_str());
        return 1;
      }
      tfs.push_back(t);
    }
    else
    {
      ROS_FATAL(
          "tagloc_manager: unexpected argument '%s' (usage: tagloc_manager [--load NAME TYPE]... "
          "[--static-tf X Y Z YAW PITCH ROLL PARENT CHILD]... [from:=to]...)",
          options[i].c_str());
      return 1;
    }
  }

  tf2_ros::StaticTransformBroadcaster static_broadcaster;
  if (!tfs.empty())
  {
    std::vector<geometry_msgs::TransformStamped> msgs;
    const ros::Time now = ros::Time::now();
    for (const StaticTf& t : tfs)
    {
      msgs.push_back(tagloc::toTransformMsg(t.T_parent_child, t.parent, t.child, now));
    }
    static_broadcaster.sendTransform(msgs);
  }

  nodelet::Loader loader(true);
  for (const Load& l : loads)
  {
    const std::string name = ros::names::resolve(l.name, false);
    // resolved as `nodelet load` resolves its own: in the manager's namespace, a private ~name in the nodelet's
    const auto resolve = [&](const std::string& n)
    {
      return n.rfind('~', 0) == 0 ? name + "/" + n.substr(n.size() > 1 && n[1] == '/' ? 2 : 1)
                                  : ros::names::resolve(n, false);
    };
    nodelet::M_string remappings;
    for (const auto& r : remaps)
    {
      remappings[resolve(r.first)] = resolve(r.second);
    }
    if (!loader.load(name, l.type, remappings, nodelet::V_string{}))
    {
      ROS_FATAL("tagloc_manager: could not load the nodelet %s of type %s (see the messages above)", name.c_str(),
                l.type.c_str());
      return 1;
    }
  }
  // The global queue (the manager's services) served as tagloc's own queues are (QueueThread): woken by each callback,
  // and once a second, not ten times as ros::spin() (roscpp's shutdown disables the queue, which wakes this).
  ros::CallbackQueue* queue = ros::getGlobalCallbackQueue();
  while (ros::ok())
  {
    queue->callAvailable(ros::WallDuration(1.0));
  }
  return 0;
}
