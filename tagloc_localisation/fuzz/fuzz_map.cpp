// libFuzzer target: any bytes as a map file's text into tagMapFromYaml. It must never throw or crash; an error names
// the source; an accepted map satisfies the rules of docs/MAP_FORMAT.md and survives a save and a load unchanged.
// A violation aborts (a finding).
#include <cmath>
#include <cstdint>
#include <string>

#include "fuzz_input.h"
#include "tagloc_localisation/detector.h"
#include "tagloc_localisation/se3.h"
#include "tagloc_localisation/tag_map.h"

namespace
{
const char* kSource = "fuzz.yaml";

bool isRotation(const Eigen::Matrix3d& R)
{
  return R.allFinite() && (R.transpose() * R - Eigen::Matrix3d::Identity()).norm() < 1e-9 &&
         std::abs(R.determinant() - 1.0) < 1e-9;
}

bool samePose(const Eigen::Isometry3d& a, const Eigen::Isometry3d& b)
{
  const double scale = std::max(1.0, a.translation().norm());
  return (a.translation() - b.translation()).norm() <= 1e-10 * scale && tagloc::rotationDistance(a, b) <= 1e-9;
}

bool sameNumber(double a, double b)
{
  return std::abs(a - b) <= 1e-10 * std::max(1.0, std::abs(a));
}
}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, std::size_t size)
{
  const std::string text(reinterpret_cast<const char*>(data), size);
  tagloc::TagMap map;
  std::string error;
  if (!tagloc::tagMapFromYaml(text, kSource, &map, &error))
  {
    FUZZ_CHECK(error.rfind(std::string(kSource) + ": ", 0) == 0 && error.size() > std::string(kSource).size() + 2);
    return 0;
  }
  const int max_id = tagloc::familyMaxId(map.family);
  FUZZ_CHECK(max_id >= 0);
  FUZZ_CHECK(!map.world_frame.empty());
  FUZZ_CHECK(!map.tags.empty() && map.hasTag(map.reference_tag));
  for (const auto& [id, tag] : map.tags)
  {
    FUZZ_CHECK(id == tag.id && id >= 0 && id <= max_id);
    FUZZ_CHECK(std::isfinite(tag.size) && tag.size > 0.0);
    FUZZ_CHECK(tag.T_world_tag.translation().allFinite() && isRotation(tag.T_world_tag.linear()));
  }
  for (const tagloc::MapEdge& e : map.edges)
  {
    FUZZ_CHECK(e.parent >= 0 && e.parent <= max_id && e.child >= 0 && e.child <= max_id && e.parent != e.child);
    FUZZ_CHECK(e.T_parent_child.translation().allFinite() && isRotation(e.T_parent_child.linear()));
    FUZZ_CHECK(std::isfinite(e.translation_std) && std::isfinite(e.rotation_std));
  }

  // Save and load: the same map.
  const std::string saved = tagloc::tagMapToYaml(map);
  tagloc::TagMap back;
  FUZZ_CHECK(tagloc::tagMapFromYaml(saved, kSource, &back, &error));
  FUZZ_CHECK(back.family == map.family && back.world_frame == map.world_frame &&
             back.reference_tag == map.reference_tag);
  FUZZ_CHECK(back.tags.size() == map.tags.size() && back.edges.size() == map.edges.size());
  for (const auto& [id, tag] : map.tags)
  {
    const auto it = back.tags.find(id);
    FUZZ_CHECK(it != back.tags.end());
    FUZZ_CHECK(sameNumber(it->second.size, tag.size) && samePose(it->second.T_world_tag, tag.T_world_tag));
  }
  for (std::size_t i = 0; i < map.edges.size(); ++i)
  {
    const tagloc::MapEdge &a = map.edges[i], &b = back.edges[i];
    FUZZ_CHECK(a.parent == b.parent && a.child == b.child && a.frames == b.frames);
    FUZZ_CHECK(samePose(a.T_parent_child, b.T_parent_child));
    FUZZ_CHECK(sameNumber(a.translation_std, b.translation_std) && sameNumber(a.rotation_std, b.rotation_std));
  }
  return 0;
}
