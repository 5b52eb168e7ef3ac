// gtests of the registration parameters: the struct's defaults are those of config/registration.yaml and of the
// README table (one source of truth), every parameter is validated, and the derived values are coupled.
#include <gtest/gtest.h>
#include <yaml-cpp/yaml.h>

#include <cmath>
#include <fstream>
#include <map>
#include <regex>
#include <set>
#include <sstream>

#include "tagloc_registration/registration_params.h"

namespace tagloc
{
namespace
{
const std::string kDir = TAGLOC_REGISTRATION_DIR;

/// The parameter table of the README: name -> default as written (without backticks).
std::map<std::string, std::string> readmeDefaults()
{
  std::ifstream in(kDir + "/README.md");
  std::map<std::string, std::string> table;
  std::string line;
  bool in_parameters = false;
  const std::regex tick("`([^`]*)`");
  while (std::getline(in, line))
  {
    if (line.rfind("## ", 0) == 0)
    {
      in_parameters = line.rfind("## Parameters", 0) == 0;
      continue;
    }
    if (!in_parameters || line.rfind("| `", 0) != 0)
    {
      continue;
    }
    std::vector<std::string> cells;
    std::stringstream s(line.substr(1));
    std::string cell;
    while (std::getline(s, cell, '|'))
    {
      cells.push_back(cell);
    }
    if (cells.size() < 3)
    {
      continue;
    }
    std::vector<std::string> names, defaults;
    for (std::sregex_iterator i(cells[0].begin(), cells[0].end(), tick), end; i != end; ++i)
    {
      names.push_back((*i)[1]);
    }
    for (std::sregex_iterator i(cells[2].begin(), cells[2].end(), tick), end; i != end; ++i)
    {
      defaults.push_back((*i)[1]);
    }
    EXPECT_EQ(names.size(), defaults.size()) << line;
    for (std::size_t k = 0; k < names.size() && k < defaults.size(); ++k)
    {
      table[names[k]] = defaults[k];
    }
  }
  return table;
}

/// Compares a default with a text (YAML scalar syntax), as the type of the member.
template <class T>
void expectSame(const std::string& where, const std::string& name, const T& value, const YAML::Node& node)
{
  ASSERT_TRUE(node.IsDefined() && node.IsScalar()) << where << " has no value for " << name;
  EXPECT_EQ(node.as<T>(), value) << where << ": " << name << " = " << node.as<std::string>();
}

TEST(RegistrationParams, DefaultsAreThoseOfTheYamlFile)
{
  const YAML::Node yaml = YAML::LoadFile(kDir + "/config/registration.yaml");
  RegistrationParams defaults;
  std::set<std::string> visited;
  visitParameters(defaults,
                  [&](const char* name, auto& value)
                  {
                    visited.insert(name);
                    expectSame("config/registration.yaml", name, value, yaml[name]);
                  });
  EXPECT_EQ(visited.size(), 42u);
  for (const auto& entry : yaml)
  {
    EXPECT_TRUE(visited.count(entry.first.as<std::string>()))
        << "config/registration.yaml sets " << entry.first.as<std::string>() << ", which the nodelet does not read";
  }
}

TEST(RegistrationParams, DefaultsAreThoseOfTheReadme)
{
  const std::map<std::string, std::string> readme = readmeDefaults();
  ASSERT_FALSE(readme.empty());
  RegistrationParams defaults;
  std::set<std::string> visited{"map_path"};
  visitParameters(defaults,
                  [&](const char* name, auto& value)
                  {
                    visited.insert(name);
                    const auto it = readme.find(name);
                    ASSERT_NE(it, readme.end()) << "README parameter table lacks " << name;
                    expectSame("README.md", name, value, YAML::Load(it->second));
                  });
  for (const auto& [name, value] : readme)
  {
    EXPECT_TRUE(visited.count(name)) << "README lists " << name << " (" << value
                                     << "), which the nodelet does not read";
  }
  EXPECT_EQ(readme.at("map_path"), "$HOME/.ros/tagloc_map.yaml");
}

TEST(RegistrationParams, GatesDefaultKeepAmbiguousViews)
{
  // The consensus of all frames picks the planar solution of an ambiguous view (pair_estimator.h).
  EXPECT_DOUBLE_EQ(QualityGates().max_ambiguity_ratio, 1.0);
}

RegistrationParams valid()
{
  RegistrationParams p;
  p.map_path = "/tmp/map.yaml";
  return p;
}

std::vector<std::string> namesOf(const std::vector<ParameterError>& errors)
{
  std::vector<std::string> names;
  for (const auto& e : errors)
  {
    names.push_back(e.name);
  }
  return names;
}

TEST(RegistrationParams, DefaultsAreValid)
{
  EXPECT_TRUE(checkParameters(valid()).empty());
}

TEST(RegistrationParams, EachBadValueNamesItsParameter)
{
  using Edit = void (*)(RegistrationParams&);
  const std::vector<std::pair<std::string, Edit>> cases = {
      {"tag_family", [](RegistrationParams& p) { p.tag_family = "tag99h99"; }},
      {"tag_size", [](RegistrationParams& p) { p.tag_size = 0.0; }},
      {"tag_size", [](RegistrationParams& p) { p.tag_size = std::nan(""); }},
      {"reference_tag", [](RegistrationParams& p) { p.reference_tag = 587; }},
      {"reference_tag", [](RegistrationParams& p) { p.reference_tag = -1; }},
      {"world_frame", [](RegistrationParams& p) { p.world_frame = ""; }},
      {"map_path", [](RegistrationParams& p) { p.map_path = ""; }},
      {"min_frames", [](RegistrationParams& p) { p.min_frames = 2; }},
      {"min_frames", [](RegistrationParams& p) { p.min_frames = 1001; }},
      {"timeout", [](RegistrationParams& p) { p.timeout = 0.0; }},
      {"timeout", [](RegistrationParams& p) { p.timeout = 601.0; }},
      {"timeout", [](RegistrationParams& p) { p.timeout = std::nan(""); }},
      {"clock_stall_timeout", [](RegistrationParams& p) { p.clock_stall_timeout = -1.0; }},
      {"queue_size", [](RegistrationParams& p) { p.queue_size = 0; }},
      {"preview_rate", [](RegistrationParams& p) { p.preview_rate = -1.0; }},
      {"max_hamming", [](RegistrationParams& p) { p.gates.max_hamming = 4; }},
      {"min_decision_margin", [](RegistrationParams& p) { p.gates.min_decision_margin = -1.0; }},
      {"max_reprojection_error", [](RegistrationParams& p) { p.gates.max_reprojection_error = 0.0; }},
      {"max_ambiguity_ratio", [](RegistrationParams& p) { p.gates.max_ambiguity_ratio = 1.5; }},
      {"max_viewing_angle", [](RegistrationParams& p) { p.gates.max_viewing_angle = 2.0; }},
      {"max_distance", [](RegistrationParams& p) { p.gates.max_distance = 0.1; }},
      {"image_border", [](RegistrationParams& p) { p.gates.image_border = -1.0; }},
      {"max_translation_std", [](RegistrationParams& p) { p.registrar.estimator.max_translation_std = 0.0; }},
      {"max_rotation_std", [](RegistrationParams& p) { p.registrar.estimator.max_rotation_std = 0.0; }},
      {"outlier_mad_k", [](RegistrationParams& p) { p.registrar.estimator.outlier_mad_k = 0.0; }},
      {"min_inlier_fraction", [](RegistrationParams& p) { p.registrar.estimator.min_inlier_fraction = 1.5; }},
      {"corner_sigma", [](RegistrationParams& p) { p.registrar.estimator.corner_sigma = -0.1; }},
      {"repeat_max_mahalanobis", [](RegistrationParams& p) { p.registrar.repeat_max_mahalanobis = 0.0; }},
      {"nthreads", [](RegistrationParams& p) { p.detector.nthreads = 0; }},
      {"base_frame", [](RegistrationParams& p) { p.base_frame = ""; }},
      {"water_density", [](RegistrationParams& p) { p.water_density = 0.0; }},
      {"water_density", [](RegistrationParams& p) { p.water_density = std::nan(""); }},
      {"surface_pressure", [](RegistrationParams& p) { p.surface_pressure = -1.0; }},
      {"imu_attitude_sigma", [](RegistrationParams& p) { p.imu_attitude_sigma = 0.0; }},
      {"imu_attitude_sigma", [](RegistrationParams& p) { p.imu_attitude_sigma = 1.0; }},
      {"imu_attitude_bias_sigma", [](RegistrationParams& p) { p.registrar.gravity.bias_sigma = -0.1; }},
      {"imu_correlation_time", [](RegistrationParams& p) { p.registrar.gravity.correlation_time = -1.0; }},
      {"imu_max_gap", [](RegistrationParams& p) { p.imu_max_gap = 0.0; }},
      {"pressure_sigma", [](RegistrationParams& p) { p.pressure_sigma = 0.0; }},
      {"pressure_max_gap", [](RegistrationParams& p) { p.pressure_max_gap = -1.0; }},
  };
  for (const auto& [name, edit] : cases)
  {
    RegistrationParams p = valid();
    edit(p);
    EXPECT_EQ(namesOf(checkParameters(p)), std::vector<std::string>{name}) << name;
  }
  RegistrationParams p = valid();
  p.min_frames = 0;
  const auto errors = checkParameters(p);
  ASSERT_EQ(errors.size(), 1u);
  EXPECT_EQ(errors[0].value, "0");
  EXPECT_EQ(errors[0].why, "must be 3..1000");
}

TEST(RegistrationParams, FinaliseCouplesTheNestedParameters)
{
  RegistrationParams p = valid();
  p.tag_family = "tag25h9";
  p.tag_size = 0.1;
  p.reference_tag = 4;
  p.world_frame = "pool";
  p.gates.max_hamming = 2;
  finalise(&p);
  EXPECT_EQ(p.registrar.family, "tag25h9");
  EXPECT_DOUBLE_EQ(p.registrar.tag_size, 0.1);
  EXPECT_EQ(p.registrar.reference_tag, 4);
  EXPECT_EQ(p.registrar.world_frame, "pool");
  EXPECT_EQ(p.detector.family, "tag25h9");
  EXPECT_EQ(p.detector.max_hamming, 2);
  EXPECT_EQ(p.registrar.estimator.min_inliers, 5u);  // min_frames 15: the estimator's own floor
  p.min_frames = 3;
  finalise(&p);
  EXPECT_EQ(p.registrar.estimator.min_inliers, 3u);  // fewer frames asked: all of them must agree
}

}  // namespace
}  // namespace tagloc
