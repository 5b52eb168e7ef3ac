/**
 * @file bench_latency.cpp
 * @brief tagloc_bench_latency: end-to-end latency of the localisation nodelet, image to pose.
 *
 * Subscribes to `image` (sensor_msgs/Image) and `pose` (geometry_msgs/PoseWithCovarianceStamped), notes the wall
 * time each arrives and matches them by stamp: latency = arrival of the pose - arrival of its image here (both
 * through the same ROS transport from the bag player, so the figure is the nodelet's queueing + callback + publish +
 * the pose's transport; the image's own transport and deserialisation, the same in both, cancel out).
 * With `~cpu_of` (a node's name, e.g. /tagloc_manager) also the CPU time (user + system, every thread, /proc) of
 * that node's process (a nodelet manager: every nodelet in it) per image, from the first image to the last (the node's
 * pid from its getPid call). Ends `~idle` s (wall) after the last message once one was seen, or after `~timeout` s,
 * printing "latency_ms <label> images=.. poses=.. p50=.. p95=.. max=.. [cpu_ms_per_image=..]" (and appending it to
 * `~out` when set). Reports only.
 */
#include <geometry_msgs/PoseWithCovarianceStamped.h>
#include <ros/network.h>
#include <ros/ros.h>
#include <sensor_msgs/Image.h>
#include <xmlrpcpp/XmlRpcClient.h>

#include <algorithm>
#include <cstdio>
#include <fstream>
#include <map>
#include <mutex>
#include <vector>

#include "proc_cpu.h"

namespace
{
std::mutex mutex;  // callbacks run on the spinner's threads
std::map<ros::Time, double> image_arrival;
std::vector<double> latencies;
double last_message = 0.0;
unsigned long images = 0;
int cpu_pid = 0;                          // the process whose CPU time is measured (0: none)
double cpu_first = -1.0, cpu_last = 0.0;  // its CPU seconds at the first and the last image
unsigned long images_at_first = 0, images_at_last = 0;

/// The pid of a running node (its URI from the master, then its getPid), 0 when it cannot be had.
int pidOfNode(const std::string& name)
{
  XmlRpc::XmlRpcValue args, result, payload;
  args[0] = ros::this_node::getName();
  args[1] = name;
  if (!ros::master::execute("lookupNode", args, result, payload, false))
  {
    return 0;
  }
  std::string host;
  uint32_t port = 0;
  if (!ros::network::splitURI(static_cast<std::string>(payload), host, port))
  {
    return 0;
  }
  XmlRpc::XmlRpcClient client(host.c_str(), static_cast<int>(port), "/");
  XmlRpc::XmlRpcValue pid_args, pid_result;
  pid_args[0] = ros::this_node::getName();
  if (!client.execute("getPid", pid_args, pid_result) || pid_result.getType() != XmlRpc::XmlRpcValue::TypeArray ||
      pid_result.size() < 3 || pid_result[2].getType() != XmlRpc::XmlRpcValue::TypeInt)
  {
    return 0;
  }
  return static_cast<int>(pid_result[2]);
}

double percentile(std::vector<double> v, double p)
{
  if (v.empty())
  {
    return 0.0;
  }
  std::sort(v.begin(), v.end());
  return v[static_cast<std::size_t>(p * (v.size() - 1) + 0.5)];
}
}  // namespace

int main(int argc, char** argv)
{
  ros::init(argc, argv, "tagloc_bench_latency");
  ros::NodeHandle nh, pnh("~");
  double idle = 3.0, timeout = 120.0;
  std::string out, label;
  pnh.param("idle", idle, idle);
  pnh.param("timeout", timeout, timeout);
  pnh.param<std::string>("out", out, "");
  pnh.param<std::string>("label", label, "");
  std::string cpu_of;
  pnh.param<std::string>("cpu_of", cpu_of, "");
  if (!cpu_of.empty())
  {
    for (int attempt = 0; attempt < 50 && cpu_pid == 0 && ros::ok(); ++attempt)
    {
      cpu_pid = pidOfNode(cpu_of);
      if (cpu_pid == 0)
      {
        ros::WallDuration(0.2).sleep();
      }
    }
    if (cpu_pid == 0)
    {
      ROS_WARN("no pid of %s: no CPU figure", cpu_of.c_str());
    }
  }
  ros::Subscriber image_sub = nh.subscribe<sensor_msgs::Image>(
      "image", 1000,
      [](const sensor_msgs::ImageConstPtr& m)
      {
        const double cpu = cpu_pid ? tagloc::bench::processCpuSeconds(cpu_pid) : 0.0;
        std::lock_guard<std::mutex> lock(mutex);
        last_message = ros::WallTime::now().toSec();
        image_arrival[m->header.stamp] = last_message;
        ++images;
        if (cpu_pid)
        {
          if (cpu_first < 0.0)
          {
            cpu_first = cpu;
            images_at_first = images;
          }
          cpu_last = cpu;
          images_at_last = images;
        }
      },
      ros::VoidConstPtr(), ros::TransportHints().tcpNoDelay());
  ros::Subscriber pose_sub = nh.subscribe<geometry_msgs::PoseWithCovarianceStamped>(
      "pose", 1000,
      [](const geometry_msgs::PoseWithCovarianceStampedConstPtr& m)
      {
        const double now = ros::WallTime::now().toSec();
        std::lock_guard<std::mutex> lock(mutex);
        last_message = now;
        const auto it = image_arrival.find(m->header.stamp);
        if (it != image_arrival.end())
        {
          latencies.push_back(1000.0 * (now - it->second));
        }
      },
      ros::VoidConstPtr(), ros::TransportHints().tcpNoDelay());
  const double start = ros::WallTime::now().toSec();
  // Callbacks run as soon as a message is deserialised (two threads: an image being deserialised does not hold up
  // a pose), not at a polling rate.
  ros::AsyncSpinner spinner(2);
  spinner.start();
  ros::WallRate rate(20.0);
  while (ros::ok())
  {
    const double now = ros::WallTime::now().toSec();
    {
      std::lock_guard<std::mutex> lock(mutex);
      if ((last_message > 0.0 && now - last_message > idle) || now - start > timeout)
      {
        break;
      }
    }
    rate.sleep();
  }
  spinner.stop();
  std::lock_guard<std::mutex> lock(mutex);
  char cpu_text[64] = "";
  if (cpu_pid && images_at_last > images_at_first)
  {
    std::snprintf(cpu_text, sizeof(cpu_text), " cpu_ms_per_image=%.2f",
                  1000.0 * (cpu_last - cpu_first) / static_cast<double>(images_at_last - images_at_first));
  }
  char line[320];
  std::snprintf(line, sizeof(line), "latency_ms %s images=%lu poses=%zu p50=%.2f p95=%.2f max=%.2f%s\n", label.c_str(),
                images, latencies.size(), percentile(latencies, 0.5), percentile(latencies, 0.95),
                latencies.empty() ? 0.0 : *std::max_element(latencies.begin(), latencies.end()), cpu_text);
  std::fputs(line, stdout);
  if (!out.empty())
  {
    std::ofstream(out, std::ios::app) << line;
  }
  return 0;
}
