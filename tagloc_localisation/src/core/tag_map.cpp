#include "tagloc_localisation/tag_map.h"

#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>
#include <yaml-cpp/yaml.h>

#include <cerrno>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <fstream>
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

std::string where(const YAML::Node& n)
{
  const YAML::Mark m = n.Mark();
  if (m.line < 0)
  {
    return "";
  }
  return " (line " + std::to_string(m.line + 1) + ")";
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
    throw ParseError{path + "." + key, "must be finite" + where(parent[key])};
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
        "# rotation_std rad). Readers ignore keys they do not know.\n";
  os << "format: " << kFormat << "\n";
  os << "family: " << map.family << "\n";
  os << "world_frame: " << map.world_frame << "\n";
  os << "reference_tag: " << map.reference_tag << "\n";
  os << "tags:\n";
  for (const auto& kv : map.tags)
  {
    const MapTag& t = kv.second;
    os << "  - {id: " << t.id << ", size: " << fmt(t.size) << ", ";
    writePose(os, t.T_world_tag);
    os << "}\n";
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
  try
  {
    parse(YAML::Load(text), map);
    return true;
  }
  catch (const ParseError& e)
  {
    if (error)
    {
      *error = source + ": " + e.key + ": " + e.problem;
    }
  }
  catch (const YAML::Exception& e)
  {
    if (error)
    {
      *error = source + ": not valid YAML: " + e.what();
    }
  }
  return false;
}

bool loadTagMap(const std::string& path, TagMap* map, std::string* error)
{
  std::ifstream in(path, std::ios::binary);
  if (!in)
  {
    if (error)
    {
      *error = path + ": cannot open the map file: " + std::strerror(errno);
    }
    return false;
  }
  std::ostringstream ss;
  ss << in.rdbuf();
  return tagMapFromYaml(ss.str(), path, map, error);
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
