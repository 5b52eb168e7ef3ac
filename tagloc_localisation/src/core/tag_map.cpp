#include "tagloc_localisation/tag_map.h"

#include <fcntl.h>
#ifdef __GLIBC__
#include <malloc.h>
#endif
#include <sys/stat.h>
#include <unistd.h>
#include <yaml-cpp/depthguard.h>
#include <yaml-cpp/yaml.h>

#include <algorithm>
#include <cerrno>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <iomanip>
#include <set>
#include <sstream>

#include "tagloc_localisation/detector.h"
#include "tagloc_localisation/se3.h"

namespace tagloc
{
namespace
{
constexpr const char* kFormat = "tagloc_map/1";
/// yaml-cpp's parser (0.6.3 and 0.7) throws DeepRecursion at depth 500: the deepest document it reads.
constexpr int kYamlMaxDepth = 499;
/// A gravity whose norm is further than this from 1 is refused; a closer one is normalised.
constexpr double kGravityNormTolerance = 1e-2;

std::string fmt(double v)
{
  std::ostringstream os;
  os << std::setprecision(12) << v;
  std::string s = os.str();
  if (s.find_first_of(".eEn") == std::string::npos)
  {
    s += ".0";
  }
  return s;
}

/// A string as a YAML scalar: plain when it reads back as itself, else quoted and escaped (yaml-cpp's emitter).
std::string yamlString(const std::string& s)
{
  YAML::Emitter e;
  e << s;
  return e.c_str();
}

void writePose(std::ostream& os, const Eigen::Isometry3d& T)
{
  const Eigen::Vector3d t = T.translation();
  const Eigen::Quaterniond q = quaternionOf(T);
  os << "position: {x: " << fmt(t.x()) << ", y: " << fmt(t.y()) << ", z: " << fmt(t.z())
     << "}, orientation: {x: " << fmt(q.x()) << ", y: " << fmt(q.y()) << ", z: " << fmt(q.z()) << ", w: " << fmt(q.w())
     << "}";
}

/// Thrown inside the parser with the key path and the problem; turned into the error string at the top.
struct ParseError
{
  std::string key;
  std::string problem;
};

YAML::Node require(const YAML::Node& parent, const std::string& key, const std::string& path)
{
  const YAML::Node n = parent[key];
  if (!n.IsDefined() || n.IsNull())
  {
    throw ParseError{path.empty() ? key : path + "." + key, "missing"};
  }
  return n;
}

std::string where(const YAML::Mark& m)
{
  if (m.line < 0)
  {
    return "";
  }
  return " (line " + std::to_string(m.line + 1) + ")";
}

std::string where(const YAML::Node& n)
{
  return where(n.Mark());
}

template <typename T>
T get(const YAML::Node& parent, const std::string& key, const std::string& path, const char* type_name)
{
  const YAML::Node n = require(parent, key, path);
  const std::string full = path.empty() ? key : path + "." + key;
  if (!n.IsScalar())
  {
    throw ParseError{full, std::string("expected ") + type_name + where(n)};
  }
  try
  {
    return n.as<T>();
  }
  catch (const YAML::Exception&)
  {
    throw ParseError{full, std::string("expected ") + type_name + ", got '" + n.Scalar() + "'" + where(n)};
  }
}

double getFinite(const YAML::Node& parent, const std::string& key, const std::string& path)
{
  const double v = get<double>(parent, key, path, "a number");
  if (!std::isfinite(v))
  {
    throw ParseError{path.empty() ? key : path + "." + key, "must be finite" + where(parent[key])};
  }
  return v;
}

Eigen::Isometry3d readPose(const YAML::Node& node, const std::string& path)
{
  const YAML::Node p = require(node, "position", path);
  const YAML::Node o = require(node, "orientation", path);
  if (!p.IsMap())
  {
    throw ParseError{path + ".position", "expected a map {x, y, z}" + where(p)};
  }
  if (!o.IsMap())
  {
    throw ParseError{path + ".orientation", "expected a map {x, y, z, w}" + where(o)};
  }
  const std::string pp = path + ".position", op = path + ".orientation";
  const Eigen::Vector3d t(getFinite(p, "x", pp), getFinite(p, "y", pp), getFinite(p, "z", pp));
  const Eigen::Quaterniond q(getFinite(o, "w", op), getFinite(o, "x", op), getFinite(o, "y", op),
                             getFinite(o, "z", op));
  const double norm = q.norm();
  if (std::abs(norm - 1.0) > 1e-3)
  {
    std::ostringstream os;
    os << "not a unit quaternion (norm " << norm << ")" << where(o);
    throw ParseError{op, os.str()};
  }
  return fromTranslationQuaternion(t, q);
}

int getId(const YAML::Node& node, const std::string& key, const std::string& path, int max_id)
{
  const int id = get<int>(node, key, path, "an integer tag id");
  if (id < 0 || id > max_id)
  {
    throw ParseError{path + "." + key, "tag id " + std::to_string(id) + " is outside the family's 0.." +
                                           std::to_string(max_id) + where(node[key])};
  }
  return id;
}

std::string tooLarge(std::size_t bytes)
{
  return "(file): " + std::to_string(bytes) + " bytes, more than the " + std::to_string(kMaxMapFileBytes) +
         " a map file may have (a map of 587 tags and their edges is about 265 kB)";
}

/// After a parse of `bytes` of text: returns the heap memory freed by yaml-cpp's node tree to the system. Small maps
/// leave too little to matter.
void releaseFreedMemory(std::size_t bytes)
{
#ifdef __GLIBC__
  if (bytes > 64 * 1024)
  {
    ::malloc_trim(0);
  }
#else
  (void)bytes;
#endif
}

bool present(const YAML::Node& parent, const char* key)
{
  const YAML::Node n = parent[key];
  return n.IsDefined() && !n.IsNull();
}

/// Optional gravity (gravity, gravity_sigma, gravity_frames) and reference depth (reference_depth,
/// reference_depth_sigma); the depth only with gravity.
void parseGravity(const YAML::Node& root, TagMap* map)
{
  if (present(root, "gravity"))
  {
    const YAML::Node g = root["gravity"];
    if (!g.IsMap())
    {
      throw ParseError{"gravity", "expected a map {x, y, z} (unit down vector in world_frame)" + where(g)};
    }
    const Eigen::Vector3d v(getFinite(g, "x", "gravity"), getFinite(g, "y", "gravity"), getFinite(g, "z", "gravity"));
    const double norm = v.norm();
    if (std::abs(norm - 1.0) > kGravityNormTolerance)
    {
      std::ostringstream os;
      os << "not a unit vector (norm " << norm
         << "; the unit \"down\" direction in world_frame, e.g. {x: 0, y: 0, z: -1})" << where(g);
      throw ParseError{"gravity", os.str()};
    }
    MapGravity gravity;
    // Normalised unless already unit to the writer's precision (a saved map then reads back to the same text).
    gravity.down = std::abs(norm - 1.0) > 1e-9 ? Eigen::Vector3d(v / norm) : v;
    if (present(root, "gravity_sigma"))
    {
      gravity.sigma = getFinite(root, "gravity_sigma", "");
      if (!(gravity.sigma > 0.0 && gravity.sigma < 1.0))
      {
        throw ParseError{"gravity_sigma", "must be > 0 and < 1 (radians)" + where(root["gravity_sigma"])};
      }
    }
    if (present(root, "gravity_frames"))
    {
      const int frames = get<int>(root, "gravity_frames", "", "an integer");
      if (frames < 0)
      {
        throw ParseError{"gravity_frames", "must be >= 0" + where(root["gravity_frames"])};
      }
      gravity.frames = static_cast<unsigned>(frames);
    }
    map->gravity = gravity;
  }
  else
  {
    for (const char* key : {"gravity_sigma", "gravity_frames"})
    {
      if (present(root, key))
      {
        throw ParseError{key, "given without gravity" + where(root[key])};
      }
    }
  }
  if (present(root, "reference_depth"))
  {
    if (!map->gravity)
    {
      throw ParseError{"reference_depth",
                       "needs gravity (depth is measured along it)" + where(root["reference_depth"])};
    }
    MapDepth depth;
    depth.depth = getFinite(root, "reference_depth", "");
    if (present(root, "reference_depth_sigma"))
    {
      depth.sigma = getFinite(root, "reference_depth_sigma", "");
      if (!(depth.sigma > 0.0))
      {
        throw ParseError{"reference_depth_sigma", "must be > 0 (metres)" + where(root["reference_depth_sigma"])};
      }
    }
    map->reference_depth = depth;
  }
  else if (present(root, "reference_depth_sigma"))
  {
    throw ParseError{"reference_depth_sigma", "given without reference_depth" + where(root["reference_depth_sigma"])};
  }
}

void parse(const YAML::Node& root, TagMap* out)
{
  if (!root.IsMap())
  {
    throw ParseError{"(top level)", "expected a map with keys format, family, world_frame, reference_tag, tags"};
  }
  const std::string format = get<std::string>(root, "format", "", "a string");
  if (format != kFormat)
  {
    throw ParseError{"format", "'" + format + "' is not supported (expected " + kFormat + ")"};
  }
  TagMap map;
  map.family = get<std::string>(root, "family", "", "a string");
  const int max_id = familyMaxId(map.family);
  if (max_id < 0)
  {
    throw ParseError{"family", "unknown tag family '" + map.family + "'"};
  }
  map.world_frame = get<std::string>(root, "world_frame", "", "a string");
  if (map.world_frame.empty())
  {
    throw ParseError{"world_frame", "must not be empty"};
  }
  // A tf frame name; it is also printed in logs, where control characters would do harm.
  if (std::any_of(map.world_frame.begin(), map.world_frame.end(), [](char c) { return c < 0x20 || c > 0x7e; }))
  {
    throw ParseError{"world_frame",
                     "must be printable ASCII (a tf frame name such as map)" + where(root["world_frame"])};
  }
  map.reference_tag = getId(root, "reference_tag", "", max_id);
  const YAML::Node tags = require(root, "tags", "");
  if (!tags.IsSequence() || tags.size() == 0)
  {
    throw ParseError{"tags", "expected a non-empty list of tags" + where(tags)};
  }
  for (std::size_t i = 0; i < tags.size(); ++i)
  {
    const std::string path = "tags[" + std::to_string(i) + "]";
    const YAML::Node t = tags[i];
    if (!t.IsMap())
    {
      throw ParseError{path, "expected a map {id, size, position, orientation}" + where(t)};
    }
    MapTag tag;
    tag.id = getId(t, "id", path, max_id);
    tag.size = getFinite(t, "size", path);
    if (!(tag.size > 0.0))
    {
      throw ParseError{path + ".size", "must be > 0 metres" + where(t["size"])};
    }
    tag.T_world_tag = readPose(t, path);
    if (map.tags.count(tag.id))
    {
      throw ParseError{path + ".id", "tag " + std::to_string(tag.id) + " appears twice" + where(t["id"])};
    }
    map.tags[tag.id] = tag;
  }
  if (!map.tags.count(map.reference_tag))
  {
    throw ParseError{"reference_tag", "tag " + std::to_string(map.reference_tag) + " is not among the tags"};
  }
  const YAML::Node edges = root["edges"];
  if (edges.IsDefined() && !edges.IsNull())
  {
    if (!edges.IsSequence())
    {
      throw ParseError{"edges", "expected a list" + where(edges)};
    }
    for (std::size_t i = 0; i < edges.size(); ++i)
    {
      const std::string path = "edges[" + std::to_string(i) + "]";
      const YAML::Node e = edges[i];
      if (!e.IsMap())
      {
        throw ParseError{path, "expected a map {parent, child, frames, position, orientation}" + where(e)};
      }
      MapEdge edge;
      edge.parent = getId(e, "parent", path, max_id);
      edge.child = getId(e, "child", path, max_id);
      if (edge.parent == edge.child)
      {
        throw ParseError{path, "parent and child are the same tag" + where(e)};
      }
      const int frames = get<int>(e, "frames", path, "an integer");
      if (frames < 0)
      {
        throw ParseError{path + ".frames", "must be >= 0" + where(e["frames"])};
      }
      edge.frames = static_cast<unsigned>(frames);
      edge.T_parent_child = readPose(e, path);
      if (e["translation_std"].IsDefined())
      {
        edge.translation_std = getFinite(e, "translation_std", path);
      }
      if (e["rotation_std"].IsDefined())
      {
        edge.rotation_std = getFinite(e, "rotation_std", path);
      }
      map.edges.push_back(edge);
    }
  }
  parseGravity(root, &map);
  *out = std::move(map);
}
}  // namespace

std::string tagMapToYaml(const TagMap& map)
{
  std::ostringstream os;
  os << "# tagloc map: poses of tag frames in the world frame. Lengths in metres.\n"
        "# format: tagloc_map/1; family: AprilTag family; world_frame: the frame the poses are in (it coincides\n"
        "# with reference_tag's frame); tags: id, size (black border edge, m), position (m) and orientation (unit\n"
        "# quaternion) of H_tag^world; edges: the registered pairs the poses were computed from, each the pose of\n"
        "# child in parent (H_child^parent), the frames averaged and their spread (translation_std m,\n"
        "# rotation_std rad); optional gravity: unit down vector in world_frame, gravity_sigma (rad, 1 sigma about\n"
        "# each axis normal to it) and gravity_frames (images it came from); optional reference_depth: depth of the\n"
        "# world origin below the water surface (m) and reference_depth_sigma (m). Readers ignore keys they do not\n"
        "# know.\n";
  os << "format: " << kFormat << "\n";
  os << "family: " << yamlString(map.family) << "\n";
  os << "world_frame: " << yamlString(map.world_frame) << "\n";
  os << "reference_tag: " << map.reference_tag << "\n";
  os << "tags:\n";
  for (const auto& kv : map.tags)
  {
    const MapTag& t = kv.second;
    os << "  - {id: " << t.id << ", size: " << fmt(t.size) << ", ";
    writePose(os, t.T_world_tag);
    os << "}\n";
  }
  if (map.gravity)
  {
    const MapGravity& g = *map.gravity;
    os << "gravity: {x: " << fmt(g.down.x()) << ", y: " << fmt(g.down.y()) << ", z: " << fmt(g.down.z()) << "}\n";
    os << "gravity_sigma: " << fmt(g.sigma) << "\n";
    os << "gravity_frames: " << g.frames << "\n";
    if (map.reference_depth)
    {
      os << "reference_depth: " << fmt(map.reference_depth->depth) << "\n";
      os << "reference_depth_sigma: " << fmt(map.reference_depth->sigma) << "\n";
    }
  }
  os << "edges:";
  if (map.edges.empty())
  {
    os << " []";
  }
  os << "\n";
  for (const auto& e : map.edges)
  {
    os << "  - {parent: " << e.parent << ", child: " << e.child << ", frames: " << e.frames << ", ";
    writePose(os, e.T_parent_child);
    os << ", translation_std: " << fmt(e.translation_std) << ", rotation_std: " << fmt(e.rotation_std) << "}\n";
  }
  return os.str();
}

bool tagMapFromYaml(const std::string& text, const std::string& source, TagMap* map, std::string* error)
{
  auto fail = [&](const std::string& what)
  {
    if (error)
    {
      *error = source + ": " + what;
    }
    return false;
  };
  if (text.size() > kMaxMapFileBytes)
  {
    return fail(tooLarge(text.size()));
  }
  bool ok = false;
  std::string what;
  try
  {
    const YAML::Node root = YAML::Load(text);
    if (!root.IsDefined() || root.IsNull())
    {
      throw ParseError{"(top level)",
                       "empty: expected a map with keys format, family, world_frame, reference_tag, tags"};
    }
    parse(root, map);
    ok = true;
  }
  catch (const ParseError& e)
  {
    what = e.key + ": " + e.problem;
  }
  catch (const YAML::DeepRecursion& e)
  {
    // The depth itself is depth() on yaml-cpp 0.7 and AtDepth() (declared, never defined) on bullseye's 0.6.3: the
    // parser's fixed limit is stated instead.
    what = "(top level): nested more than " + std::to_string(kYamlMaxDepth) +
           " levels deep (a map needs 4): not a map file" + where(e.mark);
  }
  catch (const YAML::Exception& e)
  {
    what = std::string("not valid YAML: ") + e.what();
  }
  catch (const std::bad_alloc&)
  {
    what = "(top level): out of memory while parsing";
  }
  catch (const std::exception& e)
  {
    what = std::string("(top level): cannot be parsed: ") + e.what();
  }
  // The node tree is gone: give its memory back to the system (glibc keeps freed small blocks otherwise).
  releaseFreedMemory(text.size());
  return ok ? true : fail(what);
}

bool loadTagMap(const std::string& path, TagMap* map, std::string* error)
{
  auto fail = [&](const std::string& what)
  {
    if (error)
    {
      *error = path + ": " + what;
    }
    return false;
  };
  // O_NONBLOCK: opening a pipe must not wait for a writer (it is then refused as not a regular file).
  const int fd = ::open(path.c_str(), O_RDONLY | O_NONBLOCK | O_CLOEXEC);
  if (fd < 0)
  {
    return fail(std::string("cannot open the map file: ") + std::strerror(errno));
  }
  struct FdCloser
  {
    int fd;
    ~FdCloser()
    {
      ::close(fd);
    }
  } closer{fd};
  struct stat st;
  if (::fstat(fd, &st) != 0)
  {
    return fail(std::string("cannot read the map file: ") + std::strerror(errno));
  }
  if (!S_ISREG(st.st_mode))
  {
    return fail(std::string("(file): not a regular file (") +
                (S_ISDIR(st.st_mode) ? "a directory" : "a device, pipe or socket") + ")");
  }
  if (static_cast<unsigned long long>(st.st_size) > kMaxMapFileBytes)
  {
    return fail(tooLarge(static_cast<std::size_t>(st.st_size)));
  }
  // Read at most one byte more than the limit: a file that grew since fstat is still refused.
  std::string text;
  try
  {
    text.resize(kMaxMapFileBytes + 1);
  }
  catch (const std::bad_alloc&)
  {
    return fail("(file): out of memory");
  }
  std::size_t done = 0;
  while (done < text.size())
  {
    const ssize_t n = ::read(fd, &text[done], text.size() - done);
    if (n < 0)
    {
      if (errno == EINTR)
      {
        continue;
      }
      return fail(std::string("cannot read the map file: ") + std::strerror(errno));
    }
    if (n == 0)
    {
      break;
    }
    done += static_cast<std::size_t>(n);
  }
  if (done > kMaxMapFileBytes)
  {
    return fail(tooLarge(done));
  }
  text.resize(done);
  return tagMapFromYaml(text, path, map, error);
}

bool saveTagMap(const std::string& path, const TagMap& map, std::string* error)
{
  return writeFileAtomically(path, tagMapToYaml(map), error);
}

bool writeFileAtomically(const std::string& path, const std::string& contents, std::string* error,
                         const std::function<bool()>& before_rename)
{
  auto fail = [&](const std::string& what)
  {
    if (error)
    {
      *error = path + ": " + what;
    }
    return false;
  };
  if (path.empty())
  {
    return fail("empty path");
  }
  const std::size_t slash = path.find_last_of('/');
  const std::string dir = slash == std::string::npos ? "." : (slash == 0 ? "/" : path.substr(0, slash));
  std::string tmpl = path + ".tmp.XXXXXX";
  std::vector<char> name(tmpl.begin(), tmpl.end());
  name.push_back('\0');
  const int fd = mkstemp(name.data());
  if (fd < 0)
  {
    return fail(std::string("cannot create a temporary file in ") + dir + ": " + std::strerror(errno));
  }
  const std::string tmp(name.data());
  auto cleanup = [&](const std::string& what)
  {
    ::unlink(tmp.c_str());
    return fail(what);
  };
  std::size_t done = 0;
  while (done < contents.size())
  {
    const ssize_t n = ::write(fd, contents.data() + done, contents.size() - done);
    if (n < 0)
    {
      if (errno == EINTR)
      {
        continue;
      }
      const std::string msg = std::string("write failed: ") + std::strerror(errno);
      ::close(fd);
      return cleanup(msg);
    }
    done += static_cast<std::size_t>(n);
  }
  ::fchmod(fd, 0644);
  if (::fsync(fd) != 0)
  {
    const std::string msg = std::string("fsync failed: ") + std::strerror(errno);
    ::close(fd);
    return cleanup(msg);
  }
  if (::close(fd) != 0)
  {
    return cleanup(std::string("close failed: ") + std::strerror(errno));
  }
  if (before_rename && !before_rename())
  {
    return cleanup("interrupted");
  }
  if (::rename(tmp.c_str(), path.c_str()) != 0)
  {
    return cleanup(std::string("rename failed: ") + std::strerror(errno));
  }
  const int dfd = ::open(dir.c_str(), O_RDONLY | O_DIRECTORY);
  if (dfd >= 0)
  {
    ::fsync(dfd);
    ::close(dfd);
  }
  return true;
}

}  // namespace tagloc
