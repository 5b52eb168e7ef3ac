// gtests of the localisation nodelet's defaults (no ROS master): every parameter LocalisationRos::readParameters()
// reads keeps the default of its struct when unset, and that default is the one config/localisation.yaml (what
// localisation.launch loads) and the README's parameter table give (one source of truth: the structs).
#include <gtest/gtest.h>
#include <yaml-cpp/yaml.h>

#include <cmath>
#include <cstdlib>
#include <fstream>
#include <iterator>
#include <map>
#include <regex>
#include <set>
#include <sstream>
#include <string>
#include <type_traits>
#include <variant>
#include <vector>

#include "tagloc_localisation/localisation_params.h"
#include "tagloc_localisation/ros_common.h"

namespace tagloc
{
namespace
{
const std::string kDir = TAGLOC_LOCALISATION_DIR;

/// A default with the type readParameters() reads it as (roscpp: bool, int, double or string).
using Value = std::variant<bool, int, double, std::string>;

const char* typeOf(const Value& value)
{
  static const char* const kNames[] = {"bool", "int", "double", "string"};
  return kNames[value.index()];
}

std::string text(const Value& value)
{
  std::ostringstream s;
  s << std::boolalpha;
  std::visit(
      [&](const auto& v)
      {
        if constexpr (std::is_same_v<std::decay_t<decltype(v)>, std::string>)
        {
          s << '"' << v << '"';
        }
        else
        {
          s << v;
        }
      },
      value);
  return s.str();
}

struct Parameter
{
  std::string name;
  Value value;
  /// Set by localisation.launch from its arg of the same name (config/localisation.yaml leaves it out).
  bool launch_arg = false;
};

/// The parameters localisation.launch sets from its args.
const std::set<std::string> kLaunchArgs = {"map_path",     "world_frame", "base_frame",
                                           "camera_frame", "tag_size",    "tag_family"};

/// The one list (visitParameters), with the default each keeps when unset; map_path's as readParameters() fills it.
std::vector<Parameter> parameters()
{
  LocalisationParams p;
  p.map_path = defaultMapPath();
  std::vector<Parameter> list;
  visitParameters(p,
                  [&](const char* name, const auto& value) {
                    list.push_back({name, Value(value), kLaunchArgs.count(name) > 0});
                  });
  return list;
}

/// Empty when node is a scalar that roscpp reads as value's type and that equals it; otherwise what is wrong.
std::string mismatch(const Value& value, const YAML::Node& node)
{
  if (!node.IsDefined() || !node.IsScalar())
  {
    return "no value";
  }
  const std::string raw = node.as<std::string>();
  return std::visit(
      [&](const auto& v) -> std::string
      {
        using T = std::decay_t<decltype(v)>;
        T read{};
        if (!YAML::convert<T>::decode(node, read))
        {
          return raw + " is not of type " + typeOf(value);  // e.g. 2.0 for an int: roscpp would round it silently
        }
        if constexpr (std::is_same_v<T, std::string>)
        {
          double number = 0.0;
          bool flag = false;
          if (node.Tag() == "?" &&
              (YAML::convert<double>::decode(node, number) || YAML::convert<bool>::decode(node, flag)))
          {
            return raw + " is a number or a bool to rosparam, not a string (quote it)";
          }
        }
        if (read != v)
        {
          return raw + ", the struct's default is " + text(value);
        }
        return "";
      },
      value);
}

std::string readFile(const std::string& path)
{
  std::ifstream in(path);
  return std::string(std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>());
}

/// A row of the README's parameter table.
struct ReadmeRow
{
  std::string type;
  std::string value;  ///< the default as written, enclosing backticks removed
};

/// The rows of the README's parameter table(s), those under a "## Parameters..." heading: name -> row.
std::map<std::string, ReadmeRow> readmeTable()
{
  // | `name` | type | default, possibly in backticks | meaning |
  const std::regex row(R"(^\| `([a-z0-9_]+)` \| ([a-z]+) \| (`([^`]*)`|[^|`]*[^|` ]) \|)");
  std::istringstream in(readFile(kDir + "/README.md"));
  std::map<std::string, ReadmeRow> table;
  bool in_parameters = false;
  for (std::string line; std::getline(in, line);)
  {
    if (line.rfind("## ", 0) == 0)
    {
      in_parameters = line.rfind("## Parameters", 0) == 0;
    }
    else if (in_parameters && line.rfind("| `", 0) == 0)
    {
      std::smatch m;
      if (!std::regex_search(line, m, row))
      {
        ADD_FAILURE() << "README parameter row not of the form | `name` | type | default | ...: " << line;
        continue;
      }
      const ReadmeRow parsed{m[2], m[4].matched ? m[4].str() : m[3].str()};
      EXPECT_TRUE(table.emplace(m[1], parsed).second) << "README lists " << m[1] << " twice";
    }
  }
  return table;
}

TEST(LocalisationDefaults, TheListHoldsEveryParameterOnce)
{
  std::set<std::string> names;
  for (const auto& parameter : parameters())
  {
    EXPECT_TRUE(names.insert(parameter.name).second) << parameter.name << " is twice in visitParameters()";
  }
  for (const auto& name : kLaunchArgs)
  {
    EXPECT_TRUE(names.count(name)) << "launch arg " << name << " is not a parameter";
  }
  EXPECT_EQ(names.size(), 90u);
  // The wrapper reads exactly that list: readParameters() has no parameter name of its own.
  const std::string source = readFile(kDir + "/src/localisation_ros.cpp");
  const auto begin = source.find("bool LocalisationRos::readParameters()");
  const auto end = source.find("\n}\n", begin);
  ASSERT_NE(begin, std::string::npos);
  ASSERT_NE(end, std::string::npos);
  const std::string body = source.substr(begin, end - begin);
  EXPECT_NE(body.find("visitParameters(params_"), std::string::npos);
  EXPECT_EQ(body.find("reader.get(\""), std::string::npos) << "readParameters() reads a parameter by name";
}

TEST(LocalisationDefaults, DefaultsAreThoseOfTheYamlFile)
{
  const YAML::Node yaml = YAML::LoadFile(kDir + "/config/localisation.yaml");
  std::set<std::string> read;
  for (const auto& parameter : parameters())
  {
    read.insert(parameter.name);
    const YAML::Node node = yaml[parameter.name];
    if (parameter.launch_arg)
    {
      // localisation.launch sets it after loading the file: a value in the file would never be used.
      EXPECT_FALSE(node.IsDefined()) << "config/localisation.yaml sets " << parameter.name
                                     << ", which localisation.launch sets from its arg";
      continue;
    }
    EXPECT_EQ(mismatch(parameter.value, node), "") << "config/localisation.yaml: " << parameter.name;
  }
  for (const auto& entry : yaml)
  {
    const std::string name = entry.first.as<std::string>();
    EXPECT_TRUE(read.count(name)) << "config/localisation.yaml sets " << name << ", which the nodelet does not read";
  }
}

TEST(LocalisationDefaults, DefaultsAreThoseOfTheReadme)
{
  const std::map<std::string, ReadmeRow> readme = readmeTable();
  ASSERT_FALSE(readme.empty());
  const char* home = std::getenv("HOME");
  std::set<std::string> read;
  for (const auto& parameter : parameters())
  {
    read.insert(parameter.name);
    const auto it = readme.find(parameter.name);
    if (it == readme.end())
    {
      ADD_FAILURE() << "README parameter table lacks " << parameter.name;
      continue;
    }
    EXPECT_EQ(it->second.type, typeOf(parameter.value)) << "README type of " << parameter.name;
    std::string value = it->second.value;
    if (parameter.name == "map_path" && value.rfind("$HOME/", 0) == 0)
    {
      value = std::string(home ? home : ".") + value.substr(5);  // as defaultMapPath() expands it
    }
    EXPECT_EQ(mismatch(parameter.value, YAML::Load(value)), "") << "README.md: " << parameter.name;
  }
  for (const auto& [name, row] : readme)
  {
    EXPECT_TRUE(read.count(name)) << "README lists " << name << " (" << row.value
                                  << "), which the nodelet does not read";
  }
  const auto map_path = readme.find("map_path");
  ASSERT_NE(map_path, readme.end());
  EXPECT_EQ(map_path->second.value, "$HOME/.ros/tagloc_map.yaml");
}

TEST(LocalisationParams, TheDefaultsPassAndEachBadValueIsNamed)
{
  EXPECT_TRUE(checkParameters(LocalisationParams()).empty());
  const auto only = [](const LocalisationParams& p) -> std::string
  {
    const std::vector<ParameterError> errors = checkParameters(p);
    return errors.size() == 1 ? errors[0].name + ": " + errors[0].why : std::to_string(errors.size()) + " errors";
  };
  LocalisationParams p;
  p.world_frame = "";
  EXPECT_EQ(only(p), "world_frame: must name a frame");
  p = LocalisationParams();
  p.odom_frame = "base_link";
  EXPECT_EQ(only(p), "odom_frame: must differ from world_frame and base_frame (empty = no odom frame)");
  p = LocalisationParams();
  p.tag_size = std::nan("");
  EXPECT_EQ(only(p), "tag_size: must be > 0 (metres)");
  p = LocalisationParams();
  p.detector.family = "tag99h99";
  EXPECT_EQ(only(p).rfind("tag_family: unknown family (known: ", 0), 0u) << only(p);
  p = LocalisationParams();
  p.detector.max_hamming = 4;
  EXPECT_EQ(only(p), "max_hamming: must be 0..3");
  p = LocalisationParams();
  p.tracker.max_prediction_age = 0.0;
  EXPECT_EQ(only(p), "tracking_max_age: must be > 0 (s)");
  p = LocalisationParams();
  p.estimator = "mean";
  EXPECT_EQ(only(p), "estimator: must be 'fused' or 'best_tag'");
  p = LocalisationParams();
  p.localiser.corner_sigma_px = -1.0;
  EXPECT_EQ(only(p), "corner_sigma: must be >= 0 (0 disables)");
  p = LocalisationParams();
  p.localiser.decisive_chi2 = 0.0;
  EXPECT_EQ(only(p), "decisive_chi2: must be > 0");
  p = LocalisationParams();
  p.localiser.max_hypotheses = 0;
  EXPECT_EQ(only(p), "max_hypotheses: must be >= 1");
  p = LocalisationParams();
  p.diagnostics_min_rate = -1.0;
  EXPECT_EQ(only(p), "diagnostics_min_rate: must be >= 0 (Hz)");
  // Several at once: all of them, in the list's order.
  p = LocalisationParams();
  p.queue_size = 0;
  p.localiser.max_iterations = 0;
  const std::vector<ParameterError> errors = checkParameters(p);
  ASSERT_EQ(errors.size(), 2u);
  EXPECT_EQ(errors[0].name, "queue_size");
  EXPECT_EQ(errors[0].value, "0");
  EXPECT_EQ(errors[1].name, "max_iterations");
  // finalise() sets the estimator from its name.
  p = LocalisationParams();
  p.estimator = "best_tag";
  finalise(&p);
  EXPECT_EQ(p.localiser.estimator, Estimator::kBestTag);
}

}  // namespace
}  // namespace tagloc

int main(int argc, char** argv)
{
  testing::InitGoogleTest(&argc, argv);
  return RUN_ALL_TESTS();
}
