// rostest gtest of the localisation wrapper's parameters: LocalisationRos built in this process (a master is needed
// for the parameters), its log captured. A parameter of the wrong type is FATAL and nothing is advertised; a value
// of the right type is read as before.
#include <gtest/gtest.h>
#include <ros/console.h>
#include <ros/ros.h>

#include <algorithm>
#include <mutex>
#include <string>
#include <utility>
#include <vector>

#include "tagloc_localisation/localisation_ros.h"

namespace tagloc
{
namespace
{
/// Every message logged since the last restarted(), with its level. One for the process, registered once and never
/// deregistered: rosconsole's deregister_appender crashes on the Noetic generation (bullseye's rosconsole 1.14).
class LogCapture : public ros::console::LogAppender
{
public:
  /// The process's capture, emptied: what it holds from here on is the caller's.
  static LogCapture& restarted()
  {
    static LogCapture* capture = []
    {
      auto* c = new LogCapture;  // lives as long as the process: rosconsole keeps a pointer to it
      ros::console::register_appender(c);
      return c;
    }();
    capture->clear();
    return *capture;
  }
  void log(ros::console::Level level, const char* str, const char*, const char*, int) override
  {
    std::lock_guard<std::mutex> lock(mutex_);
    messages_.emplace_back(level, str);
  }
  /// The messages of level that contain every one of parts.
  std::vector<std::string> find(ros::console::Level level, const std::vector<std::string>& parts)
  {
    std::lock_guard<std::mutex> lock(mutex_);
    std::vector<std::string> found;
    for (const auto& m : messages_)
    {
      const std::string& text = m.second;
      if (m.first == level && std::all_of(parts.begin(), parts.end(),
                                          [&](const std::string& p) { return text.find(p) != std::string::npos; }))
      {
        found.push_back(text);
      }
    }
    return found;
  }
  std::size_t count(ros::console::Level level)
  {
    std::lock_guard<std::mutex> lock(mutex_);
    return static_cast<std::size_t>(
        std::count_if(messages_.begin(), messages_.end(), [&](const auto& m) { return m.first == level; }));
  }

private:
  LogCapture() = default;
  void clear()
  {
    std::lock_guard<std::mutex> lock(mutex_);
    messages_.clear();
  }
  std::mutex mutex_;
  std::vector<std::pair<ros::console::Level, std::string>> messages_;
};

bool advertised(const std::string& topic)
{
  ros::master::V_TopicInfo topics;
  EXPECT_TRUE(ros::master::getTopics(topics));
  return std::any_of(topics.begin(), topics.end(), [&](const ros::master::TopicInfo& t) { return t.name == topic; });
}

/// A private handle of its own per case, with a map path that does not exist (a missing map is not fatal).
ros::NodeHandle handle(const std::string& name)
{
  ros::NodeHandle pnh("~" + name);
  pnh.setParam("map_path", "/nonexistent/tagloc_params_test_map.yaml");
  return pnh;
}

constexpr auto kFatal = ros::console::levels::Fatal;

TEST(LocalisationParams, StringForADoubleIsFatalNamingItAndNothingIsAdvertised)
{
  ros::NodeHandle nh, pnh = handle("string_tag_size");
  pnh.setParam("tag_size", "big");
  LogCapture& log = LogCapture::restarted();
  LocalisationRos localisation(nh, pnh, "string_tag_size");
  EXPECT_FALSE(localisation.ok());
  const auto fatal = log.find(kFatal, {"parameter ~tag_size = ", "big", "wrong type (expected a number)"});
  EXPECT_EQ(fatal.size(), 1u) << "no FATAL naming ~tag_size and its value";
  EXPECT_EQ(log.find(kFatal, {"not started"}).size(), 1u);
  EXPECT_FALSE(advertised(pnh.resolveName("pose")));
  EXPECT_FALSE(advertised(pnh.resolveName("detections")));
  EXPECT_FALSE(ros::service::exists(pnh.resolveName("reload_map"), false));
}

TEST(LocalisationParams, WrongTypesForAnIntABoolAndAStringAreEachFatal)
{
  ros::NodeHandle nh, pnh = handle("wrong_types");
  pnh.setParam("queue_size", "five");  // (a double for an int roscpp rounds, as before: not tested here)
  pnh.setParam("publish_tf", "yes");
  pnh.setParam("estimator", 3);
  LogCapture& log = LogCapture::restarted();
  LocalisationRos localisation(nh, pnh, "wrong_types");
  EXPECT_FALSE(localisation.ok());
  EXPECT_EQ(log.find(kFatal, {"parameter ~queue_size = ", "five", "wrong type (expected an integer)"}).size(), 1u);
  EXPECT_EQ(log.find(kFatal, {"parameter ~publish_tf = ", "yes", "wrong type (expected true or false)"}).size(), 1u);
  EXPECT_EQ(log.find(kFatal, {"parameter ~estimator = ", "3", "wrong type (expected a string)"}).size(), 1u);
  EXPECT_FALSE(advertised(pnh.resolveName("pose")));
}

TEST(LocalisationParams, OutOfRangeIsStillFatalWithTheSameMessage)
{
  ros::NodeHandle nh, pnh = handle("negative_tag_size");
  pnh.setParam("tag_size", -1.0);
  LogCapture& log = LogCapture::restarted();
  LocalisationRos localisation(nh, pnh, "negative_tag_size");
  EXPECT_FALSE(localisation.ok());
  EXPECT_EQ(log.find(kFatal, {"parameter ~tag_size = -1.000000: must be > 0 (metres)"}).size(), 1u);
  EXPECT_FALSE(advertised(pnh.resolveName("pose")));
}

TEST(LocalisationParams, AnIntegerForADoubleIsAcceptedAndTheNodeletStarts)
{
  ros::NodeHandle nh, pnh = handle("integer_tag_size");
  pnh.setParam("tag_size", 1);
  pnh.setParam("tracking", false);
  LogCapture& log = LogCapture::restarted();
  LocalisationRos localisation(nh, pnh, "integer_tag_size");
  EXPECT_TRUE(localisation.ok());
  EXPECT_EQ(log.count(kFatal), 0u);
  EXPECT_TRUE(advertised(pnh.resolveName("pose")));
  EXPECT_TRUE(ros::service::exists(pnh.resolveName("reload_map"), false));
}

}  // namespace
}  // namespace tagloc

int main(int argc, char** argv)
{
  testing::InitGoogleTest(&argc, argv);
  ros::init(argc, argv, "localisation_params_test");
  ros::NodeHandle nh;  // starts the node (the cases' handles resolve in its private namespace)
  return RUN_ALL_TESTS();
}
