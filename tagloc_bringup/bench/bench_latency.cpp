/**
 * @file bench_latency.cpp
 * @brief tagloc_bench_latency: end-to-end latency of the localisation nodelet, image to pose.
 *
 * Subscribes to `image` (sensor_msgs/Image) and `pose` (geometry_msgs/PoseWithCovarianceStamped), notes the wall
 * time each arrives and matches them by stamp: latency = arrival of the pose - arrival of its image here (both
 * through the same ROS transport from the bag player, so the figure is the nodelet's queueing + callback + publish +
 * the pose's transport; the image's own transport and deserialisation, the same in both, cancel out).
 * Ends `~idle` s (wall) after the last message once one was seen, or after `~timeout` s, printing
 * "latency_ms n=.. p50=.. p95=.. max=.. dropped=.." (and writing it to `~out` when set). Reports only.
 */
#include <geometry_msgs/PoseWithCovarianceStamped.h>
#include <ros/ros.h>
#include <sensor_msgs/Image.h>

#include <algorithm>
#include <cstdio>
#include <fstream>
#include <map>
#include <mutex>
#include <vector>

namespace
{
std::mutex mutex;  // callbacks run on the spinner's threads
std::map<ros::Time, double> image_arrival;
std::vector<double> latencies;
double last_message = 0.0;
unsigned long images = 0;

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
  ros::Subscriber image_sub = nh.subscribe<sensor_msgs::Image>(
      "image", 1000,
      [](const sensor_msgs::ImageConstPtr& m)
      {
        std::lock_guard<std::mutex> lock(mutex);
        last_message = ros::WallTime::now().toSec();
        image_arrival[m->header.stamp] = last_message;
        ++images;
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
  char line[256];
  std::snprintf(line, sizeof(line), "latency_ms %s images=%lu poses=%zu p50=%.2f p95=%.2f max=%.2f\n", label.c_str(),
                images, latencies.size(), percentile(latencies, 0.5), percentile(latencies, 0.95),
                latencies.empty() ? 0.0 : *std::max_element(latencies.begin(), latencies.end()));
  std::fputs(line, stdout);
  if (!out.empty())
  {
    std::ofstream(out, std::ios::app) << line;
  }
  return 0;
}
