/**
 * @file tag_map.h
 * @brief The tag map: poses of tag frames in the world frame plus the registered pairs they came from, and its
 * YAML file (format tagloc_map/1, see docs/MAP_FORMAT.md).
 */
#pragma once

#include <Eigen/Geometry>
#include <cstddef>
#include <functional>
#include <map>
#include <optional>
#include <string>
#include <vector>

namespace tagloc
{
struct MapTag
{
  int id = -1;
  double size = 0.0;                                              ///< black border edge, metres
  Eigen::Isometry3d T_world_tag = Eigen::Isometry3d::Identity();  ///< H_tag^world
};

/// One registered pair: the pose of the child tag in the parent tag's frame.
struct MapEdge
{
  int parent = -1;
  int child = -1;
  unsigned frames = 0;                                               ///< frames averaged into it
  Eigen::Isometry3d T_parent_child = Eigen::Isometry3d::Identity();  ///< H_child^parent
  double translation_std = 0.0;                                      ///< per-frame spread, metres
  double rotation_std = 0.0;                                         ///< per-frame spread, radians
};

/// Default of `gravity_sigma` for a map whose gravity has none (written by hand): 1 degree, radians.
constexpr double kDefaultGravitySigma = 0.0175;
/// Default of `reference_depth_sigma` for a map whose reference depth has none: metres.
constexpr double kDefaultReferenceDepthSigma = 0.1;

/// Direction of gravity in the world frame, measured with the vehicle's IMU during registration.
struct MapGravity
{
  Eigen::Vector3d down = -Eigen::Vector3d::UnitZ();  ///< unit vector along gravity, in world_frame
  double sigma = kDefaultGravitySigma;  ///< standard deviation of the direction about each axis normal to down, rad
  unsigned frames = 0;                  ///< images it was computed from (0 = not known)
};

/// Depth of the reference tag's origin (the world origin) below the water surface, from the pressure sensor.
struct MapDepth
{
  double depth = 0.0;                          ///< metres, positive below the surface
  double sigma = kDefaultReferenceDepthSigma;  ///< standard deviation, metres
};

struct TagMap
{
  std::string family = "tag36h11";
  std::string world_frame = "map";
  int reference_tag = 0;
  std::map<int, MapTag> tags;  ///< by id
  std::vector<MapEdge> edges;
  std::optional<MapGravity> gravity;        ///< keys gravity, gravity_sigma, gravity_frames; absent = not measured
  std::optional<MapDepth> reference_depth;  ///< keys reference_depth, reference_depth_sigma; only with gravity

  bool hasTag(int id) const
  {
    return tags.count(id) > 0;
  }
};

/**
 * @brief Largest map text the loader parses, bytes (1 MiB). A map of all 587 tag36h11 tags with one edge per tag is
 * about 265 kB; yaml-cpp's node tree takes about 80 bytes of memory per byte of text, so the bound keeps a parse under
 * ~100 MB and about a second of CPU. Larger files are rejected before they are read.
 */
constexpr std::size_t kMaxMapFileBytes = 1u << 20;

/// The YAML text of a map (starts with a comment giving the schema and units).
std::string tagMapToYaml(const TagMap& map);

/**
 * @brief Parses a map. Every key is checked; unknown keys are ignored. Never throws: a text longer than
 * kMaxMapFileBytes, empty, not YAML, nested deeper than yaml-cpp's parser allows, or whose contents break a rule of
 * docs/MAP_FORMAT.md (ids unique and within the family, sizes > 0, finite numbers, unit quaternions, a gravity that
 * is a unit vector within 1e-2 (normalised on load), a reference_depth only with gravity, ...) is an error, as is
 * running out of memory. `*map` is only written on success.
 * @param source name used in error messages (the file path)
 * @param error set to "<source>: <key>: <problem>" on failure
 */
bool tagMapFromYaml(const std::string& text, const std::string& source, TagMap* map, std::string* error);

/**
 * @brief Reads and parses a map file (see tagMapFromYaml). A missing or unreadable file, one that is not a regular
 * file (a directory, a device such as /dev/zero, a pipe) or one larger than kMaxMapFileBytes is an error naming it,
 * found before its contents are read. Never throws; `*map` is only written on success.
 */
bool loadTagMap(const std::string& path, TagMap* map, std::string* error);

/// Writes the map atomically (see writeFileAtomically).
bool saveTagMap(const std::string& path, const TagMap& map, std::string* error);

/**
 * @brief Replaces `path` with `contents` atomically: a temporary file in the same folder is written, flushed
 * with fsync, then renamed over path; the folder is fsynced. On any failure the previous file is left intact
 * and the temporary removed.
 * @param before_rename test hook: called after the temporary is complete; returning false aborts the save
 * (as an interruption would) with the error "interrupted".
 */
bool writeFileAtomically(const std::string& path, const std::string& contents, std::string* error,
                         const std::function<bool()>& before_rename = nullptr);

}  // namespace tagloc
