// gtests of the localisation nodelet's defaults (no ROS master): every parameter LocalisationRos::readParameters()
// reads keeps the default of its struct when unset, and that default is the one config/localisation.yaml (what
// localisation.launch loads) and the README's parameter table give (one source of truth: the structs).
#include <gtest/gtest.h>
#include <yaml-cpp/yaml.h>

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

#include "tagloc_localisation/localisation_ros.h"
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

/// The one table: every ~parameter of readParameters(), in its order, with the default it keeps when unset.
std::vector<Parameter> parameters()
{
  const LocalisationRosParams p;
  const DetectorParams& d = p.detector;
  const TagTrackerParams& tr = p.tracker;
  const LocaliserParams& l = p.localiser;
  return {
      {"map_path", defaultMapPath(), true},  // readParameters(): p.map_path = defaultMapPath()
      {"world_frame", p.world_frame, true},
      {"base_frame", p.base_frame, true},
      {"camera_frame", p.camera_frame, true},
      {"odom_frame", p.odom_frame},
      {"publish_tf", p.publish_tf},
      {"tag_size", p.tag_size, true},
      {"queue_size", p.queue_size},
      {"path_max_length", p.path_max_length},
      {"path_publish_rate", p.path_publish_rate},
      {"tag_family", d.family, true},
      {"quad_decimate", d.quad_decimate},
      {"quad_sigma", d.quad_sigma},
      {"refine_edges", d.refine_edges},
      {"refine_corners", d.refine_corners},
      {"decode_sharpening", d.decode_sharpening},
      {"nthreads", d.nthreads},
      {"max_hamming", d.max_hamming},
      {"tracking", tr.enabled},
      {"tracking_full_frame_every", tr.full_frame_every},
      {"tracking_search_period", tr.search_period},
      {"tracking_quad_decimate", tr.window_quad_decimate},
      {"tracking_small_tag", tr.small_tag_px},
      {"tracking_margin", tr.margin_fraction},
      {"tracking_min_margin", tr.min_margin_px},
      {"tracking_max_age", tr.max_prediction_age},
      {"estimator", std::string(estimatorName(l.estimator))},
      {"corner_sigma", l.corner_sigma_px},
      {"min_decision_margin", l.min_decision_margin},
      {"max_tag_reprojection_error", l.max_tag_reprojection_px},
      {"max_distance", l.max_distance},
      {"max_viewing_angle", l.max_viewing_angle},
      {"min_border_distance", l.min_border_distance_px},
      {"outlier_threshold", l.outlier_threshold_px},
      {"hypothesis_gate", l.hypothesis_gate_px},
      {"hypothesis_chi2", l.hypothesis_chi2},
      {"prior_max_age", l.prior_max_age},
      {"prior_translation_sigma", l.prior_translation_sigma},
      {"prior_rotation_sigma", l.prior_rotation_sigma},
      {"decisive_chi2", l.decisive_chi2},
      {"evidence_time", l.evidence_time},
      {"eq6_distance_scale", l.weights.distance_scale},
      {"eq6_angle_scale", l.weights.angle_scale},
      {"max_iterations", l.max_iterations},
      {"max_hypotheses", l.max_hypotheses},
      {"diagnostics_min_rate", p.diagnostics_min_rate},
  };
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

TEST(LocalisationDefaults, TheTableHoldsEveryParameterReadParametersReads)
{
  // The names readParameters() passes to the ParameterReader, directly or through its positive/nonNegative helpers.
  const std::string source = readFile(kDir + "/src/localisation_ros.cpp");
  const auto begin = source.find("bool LocalisationRos::readParameters()");
  const auto end = source.find("\n}\n", begin);
  ASSERT_NE(begin, std::string::npos);
  ASSERT_NE(end, std::string::npos);
  const std::string body = source.substr(begin, end - begin);
  const std::regex read(R"((?:reader\.get|positive|nonNegative)\("([a-z0-9_]+)\")");
  std::set<std::string> in_code;
  for (std::sregex_iterator i(body.begin(), body.end(), read), e; i != e; ++i)
  {
    in_code.insert((*i)[1]);
  }
  std::set<std::string> in_table;
  for (const auto& parameter : parameters())
  {
    EXPECT_TRUE(in_table.insert(parameter.name).second) << parameter.name << " is twice in the table";
    EXPECT_TRUE(in_code.count(parameter.name)) << "readParameters() does not read " << parameter.name;
  }
  for (const auto& name : in_code)
  {
    EXPECT_TRUE(in_table.count(name)) << "readParameters() reads " << name << ", which the table lacks";
  }
  EXPECT_EQ(in_table.size(), 46u);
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

}  // namespace
}  // namespace tagloc

int main(int argc, char** argv)
{
  testing::InitGoogleTest(&argc, argv);
  return RUN_ALL_TESTS();
}
