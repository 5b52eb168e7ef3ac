// rostest gtest: the localisation and registration nodelets loaded and unloaded ~cycles times each (default 30) into
// one manager (its load_nodelet / unload_nodelet services, the name the same every time) while the lab bag's images
// flow. Every instance must come up whole: its services advertised and answering, its output published from the
// images; after each unload its services are gone; the manager never logs "already advertised"; and the manager's
// resident memory (VmRSS of /proc/<pid>/status) may not grow by more than ~rss_growth_kb between the end of cycle
// ~rss_from (default 5) and the end of the last cycle. The RSS after every cycle is printed. Every service call has
// ~timeout: a call that does not return fails the test by name, with the state of the manager's threads, and ends it
// (instead of the whole test running into rostest's time limit). The output is subscribed afresh after each load, so
// that the subscription starts from the master's list of publishers of that moment.
#include <geometry_msgs/PoseWithCovarianceStamped.h>
#include <gtest/gtest.h>
#include <nodelet/NodeletLoad.h>
#include <nodelet/NodeletUnload.h>
#include <ros/ros.h>
#include <rosgraph_msgs/Log.h>
#include <std_srvs/Trigger.h>
#include <tagloc_msgs/TagDetectionArray.h>
#include <xmlrpcpp/XmlRpc.h>
#include <boost/function.hpp>

#include <dirent.h>

#include <atomic>
#include <chrono>
#include <fstream>
#include <functional>
#include <future>
#include <memory>
#include <mutex>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

namespace
{
/// The pid of a ROS node (its getPid over XML-RPC), -1 when it cannot be asked.
int pidOfNode(const std::string& node)
{
  XmlRpc::XmlRpcValue args, result, payload;
  args[0] = ros::this_node::getName();
  args[1] = node;
  if (!ros::master::execute("lookupNode", args, result, payload, true))
  {
    return -1;
  }
  const std::string uri = payload;  // http://host:port/
  const std::size_t host_begin = uri.find("://") + 3;
  const std::size_t port_begin = uri.find(':', host_begin) + 1;
  const std::string host = uri.substr(host_begin, port_begin - 1 - host_begin);
  const int port = std::stoi(uri.substr(port_begin, uri.find('/', port_begin) - port_begin));
  XmlRpc::XmlRpcClient client(host.c_str(), port, "/");
  XmlRpc::XmlRpcValue pid_args, pid_result;
  pid_args[0] = ros::this_node::getName();
  if (!client.execute("getPid", pid_args, pid_result) || pid_result.getType() != XmlRpc::XmlRpcValue::TypeArray ||
      static_cast<int>(pid_result[0]) != 1)
  {
    return -1;
  }
  return static_cast<int>(pid_result[2]);
}

/// VmRSS of a process, kB (-1 when it is gone).
long rssKb(int pid)
{
  std::ifstream status("/proc/" + std::to_string(pid) + "/status");
  std::string line;
  while (std::getline(status, line))
  {
    if (line.rfind("VmRSS:", 0) == 0)
    {
      return std::stol(line.substr(6));
    }
  }
  return -1;
}

/// Waits until predicate() or timeout (s, wall); returns predicate().
bool waitFor(const std::function<bool()>& predicate, double timeout)
{
  const auto end = std::chrono::steady_clock::now() + std::chrono::duration<double>(timeout);
  while (!predicate())
  {
    if (std::chrono::steady_clock::now() > end || !ros::ok())
    {
      return predicate();
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  }
  return true;
}

/// The threads of a process: "tid name state wchan" a line each (what a hung process waits on).
std::string threadStates(int pid)
{
  std::ostringstream out;
  const std::string dir = "/proc/" + std::to_string(pid) + "/task/";
  DIR* tasks = opendir(dir.c_str());
  if (!tasks)
  {
    return "  (no " + dir + ")\n";
  }
  while (const dirent* entry = readdir(tasks))
  {
    const std::string tid = entry->d_name;
    std::string line, wchan;
    if (tid[0] == '.' || !std::getline(std::ifstream(dir + tid + "/stat"), line))
    {
      continue;
    }
    std::ifstream(dir + tid + "/wchan") >> wchan;
    const std::size_t open = line.find('('), close = line.rfind(')');
    if (open != std::string::npos && close != std::string::npos && close + 2 < line.size())
    {
      out << "  " << tid << " " << line.substr(open + 1, close - open - 1) << " " << line[close + 2] << " " << wchan
          << "\n";
    }
  }
  closedir(tasks);
  return out.str();
}

/// ros::service::call within timeout (s, wall). A call that does not return in time is left running on a thread of
/// its own and false is returned with *hung set.
template <class Service>
bool callWithin(const std::string& name, Service* service, double timeout, bool* hung)
{
  auto shared = std::make_shared<Service>(*service);
  auto done = std::make_shared<std::promise<bool>>();
  std::future<bool> result = done->get_future();
  std::thread([name, shared, done] { done->set_value(ros::service::call(name, *shared)); }).detach();
  if (result.wait_for(std::chrono::duration<double>(timeout)) != std::future_status::ready)
  {
    *hung = true;
    return false;
  }
  *service = *shared;
  return result.get();
}

/// One kind of nodelet cycled.
struct Kind
{
  std::string type;                   ///< plugin
  std::string name;                   ///< the same for every instance
  std::vector<std::string> services;  ///< private services every instance must advertise
  std::string trigger;                ///< a Trigger service called once per instance (must succeed)
  std::string output;                 ///< a private topic an instance publishes from the images (pose, detections)
  std::vector<std::string> remap_from, remap_to;  ///< resolved names
};

class NodeletCycles : public ::testing::Test
{
protected:
  void SetUp() override
  {
    ros::NodeHandle pnh("~");
    pnh.param("manager", manager_, std::string("/tagloc_manager"));
    pnh.param("cycles", cycles_, 30);
    pnh.param("rss_from", rss_from_, 5);
    pnh.param("rss_growth_kb", rss_growth_kb_, 8192);
    pnh.param("timeout", timeout_, 30.0);
    pnh.param("kinds", kinds_, std::string("localisation registration"));
    rosout_ = nh_.subscribe("/rosout", 1000, &NodeletCycles::onLog, this);
    spinner_.start();
  }

  void onLog(const rosgraph_msgs::Log& log)
  {
    if (log.msg.find("already advertised") != std::string::npos)
    {
      std::lock_guard<std::mutex> lock(mutex_);
      already_advertised_.push_back(log.name + ": " + log.msg);
    }
  }

  /// Loads and unloads kind ~cycles times; returns VmRSS (kB) after each unload.
  std::vector<long> cycle(const Kind& kind, int pid)
  {
    std::atomic<int> outputs{0};
    const std::string topic = kind.name + "/" + kind.output;
    const auto subscribeOutput = [&]
    {
      return kind.output == "pose"
                 ? nh_.subscribe<geometry_msgs::PoseWithCovarianceStamped>(
                       topic, 10,
                       boost::function<void(const geometry_msgs::PoseWithCovarianceStamped::ConstPtr&)>(
                           [&outputs](const geometry_msgs::PoseWithCovarianceStamped::ConstPtr&) { ++outputs; }))
                 : nh_.subscribe<tagloc_msgs::TagDetectionArray>(
                       topic, 10,
                       boost::function<void(const tagloc_msgs::TagDetectionArray::ConstPtr&)>(
                           [&outputs](const tagloc_msgs::TagDetectionArray::ConstPtr&) { ++outputs; }));
    };
    const auto hang = [&](const std::string& call)
    {
      ADD_FAILURE() << call << " did not return within " << timeout_ << " s; the manager's threads (tid name state "
                    << "wchan):\n"
                    << threadStates(pid);
    };
    std::vector<long> rss;
    const int failures_before = ::testing::UnitTest::GetInstance()->current_test_info()->result()->total_part_count();
    for (int i = 1; i <= cycles_; ++i)
    {
      SCOPED_TRACE(kind.type + " cycle " + std::to_string(i));
      nodelet::NodeletLoad load;
      load.request.name = kind.name;
      load.request.type = kind.type;
      load.request.remap_source_args = kind.remap_from;
      load.request.remap_target_args = kind.remap_to;
      bool hung = false;
      EXPECT_TRUE(callWithin(manager_ + "/load_nodelet", &load, timeout_, &hung));
      if (hung)
      {
        hang("load_nodelet " + kind.name);
        hung_ = true;
        break;
      }
      EXPECT_TRUE(load.response.success);
      for (const std::string& s : kind.services)
      {
        EXPECT_TRUE(ros::service::waitForService(kind.name + "/" + s, ros::Duration(timeout_)))
            << kind.name + "/" + s << " not advertised";
      }
      // after the load: the subscription starts from the publisher of this instance
      ros::Subscriber output_sub = subscribeOutput();
      std_srvs::Trigger trigger;
      const std::string trigger_name = kind.name + "/" + kind.trigger;
      if (!callWithin(trigger_name, &trigger, timeout_, &hung))
      {
        if (hung)
        {
          hang(trigger_name);
          hung_ = true;
          break;
        }
        // Says whether the instance has no service or the call failed on the way: the master's view and a second
        // call a second later.
        const bool listed = ros::service::exists(trigger_name, false);
        ros::WallDuration(1.0).sleep();
        std_srvs::Trigger again;
        const bool answered = callWithin(trigger_name, &again, timeout_, &hung);
        ADD_FAILURE() << trigger_name << " did not answer (then: listed by the master " << listed
                      << ", a second call 1 s later " << (answered ? "answered" : "did not answer either") << ")";
        trigger = again;
      }
      EXPECT_TRUE(trigger.response.success) << trigger.response.message;
      const int before = outputs;
      EXPECT_TRUE(waitFor([&] { return outputs > before; }, timeout_)) << "no " << kind.output << " from the images";

      output_sub.shutdown();

      nodelet::NodeletUnload unload;
      unload.request.name = kind.name;
      EXPECT_TRUE(callWithin(manager_ + "/unload_nodelet", &unload, timeout_, &hung));
      if (hung)
      {
        hang("unload_nodelet " + kind.name);
        hung_ = true;
        break;
      }
      EXPECT_TRUE(unload.response.success);
      for (const std::string& s : kind.services)
      {
        EXPECT_TRUE(waitFor([&] { return !ros::service::exists(kind.name + "/" + s, false); }, timeout_))
            << kind.name + "/" + s << " still advertised after the unload";
      }
      rss.push_back(rssKb(pid));
      EXPECT_GT(rss.back(), 0) << "the manager is gone";
      if (::testing::UnitTest::GetInstance()->current_test_info()->result()->total_part_count() > failures_before)
      {
        break;  // the first broken instance is the finding
      }
    }
    return rss;
  }

  void checkRss(const std::string& what, const std::vector<long>& rss)
  {
    std::ostringstream line;
    for (std::size_t i = 0; i < rss.size(); ++i)
    {
      line << (i ? " " : "") << rss[i];
    }
    ROS_INFO("%s: manager VmRSS (kB) after each cycle: %s", what.c_str(), line.str().c_str());
    RecordProperty(what + "_rss_kb", line.str());
    ASSERT_EQ(static_cast<int>(rss.size()), cycles_);
    const long growth = rss.back() - rss[static_cast<std::size_t>(rss_from_ - 1)];
    ROS_INFO("%s: growth from cycle %d to %d: %+ld kB (bound %d kB)", what.c_str(), rss_from_, cycles_, growth,
             rss_growth_kb_);
    RecordProperty(what + "_rss_growth_kb", std::to_string(growth));
    EXPECT_LT(growth, rss_growth_kb_) << what << ": the manager grew by " << growth << " kB from cycle " << rss_from_
                                      << " to " << cycles_;
  }

  ros::NodeHandle nh_;
  ros::AsyncSpinner spinner_{2};
  ros::Subscriber rosout_;
  std::mutex mutex_;
  std::vector<std::string> already_advertised_;
  std::string manager_;
  int cycles_ = 30, rss_from_ = 5, rss_growth_kb_ = 8192;
  double timeout_ = 30.0;
  std::string kinds_;

public:
  static bool hung_;  ///< a call never returned: main exits without waiting for it
};

bool NodeletCycles::hung_ = false;

TEST_F(NodeletCycles, LocalisationThenRegistration)
{
  ASSERT_TRUE(ros::service::waitForService(manager_ + "/load_nodelet", ros::Duration(timeout_)));
  const int pid = pidOfNode(manager_);
  ASSERT_GT(pid, 0) << "the manager's pid";
  ASSERT_GT(rssKb(pid), 0);

  const Kind localisation{"tagloc_localisation/LocalisationNodelet",
                          "/tagloc_cycled_localisation",
                          {"reload_map"},
                          "reload_map",
                          "pose",
                          {"/image", "/camera_info"},
                          {"/camera/image_raw", "/camera/camera_info"}};
  if (kinds_.find("localisation") != std::string::npos)
  {
    const std::vector<long> rss = cycle(localisation, pid);
    ASSERT_FALSE(hung_);
    checkRss("localisation", rss);
  }

  const Kind registration{"tagloc_registration/RegistrationNodelet",
                          "/tagloc_cycled_registration",
                          {"register_pair", "save_map", "reset"},
                          "reset",
                          "detections",
                          {},
                          {}};
  if (kinds_.find("registration") != std::string::npos)
  {
    const std::vector<long> rss = cycle(registration, pid);
    ASSERT_FALSE(hung_);
    checkRss("registration", rss);
  }

  EXPECT_EQ(pidOfNode(manager_), pid) << "the manager was restarted";
  std::lock_guard<std::mutex> lock(mutex_);
  for (const std::string& m : already_advertised_)
  {
    ADD_FAILURE() << m;
  }
}
}  // namespace

int main(int argc, char** argv)
{
  testing::InitGoogleTest(&argc, argv);
  ros::init(argc, argv, "nodelet_cycles");
  const int result = RUN_ALL_TESTS();  // writes the results file
  if (NodeletCycles::hung_)
  {
    std::_Exit(result);  // a thread is still inside the call that hung
  }
  return result;
}
