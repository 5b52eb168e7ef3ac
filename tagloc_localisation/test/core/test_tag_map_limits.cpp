// Hostile map files: the loader refuses each with an error naming the file, the key and the problem, without
// reading more than kMaxMapFileBytes, and never throws.
#include <gtest/gtest.h>
#include <sys/stat.h>
#include <unistd.h>

#include <cmath>
#include <cstdio>
#include <fstream>
#include <random>
#include <sstream>

#include "tagloc_localisation/detector.h"
#include "tagloc_localisation/se3.h"
#include "tagloc_localisation/tag_map.h"

namespace
{
const char* kSource = "/maps/m.yaml";

struct Result
{
  bool ok = false;
  std::string error;
  tagloc::TagMap map;
};

Result parseText(const std::string& text)
{
  Result r;
  r.ok = tagloc::tagMapFromYaml(text, kSource, &r.map, &r.error);
  return r;
}

/// The error for a map text ("" when it parses); every error must start with the source name.
std::string errorOf(const std::string& text)
{
  const Result r = parseText(text);
  if (!r.ok)
  {
    EXPECT_EQ(r.error.rfind(std::string(kSource) + ": ", 0), 0u) << r.error;
  }
  return r.ok ? "" : r.error;
}

bool contains(const std::string& s, const std::string& part)
{
  return s.find(part) != std::string::npos;
}

std::string tempDir()
{
  char tmpl[] = "/tmp/tagloc_map_limits.XXXXXX";
  const char* d = mkdtemp(tmpl);
  return d ? d : "/tmp";
}

/// Bytes this process has read through read() and friends so far (/proc/self/io rchar), -1 if unknown.
long long bytesRead()
{
  std::ifstream in("/proc/self/io");
  std::string key;
  long long value = -1;
  while (in >> key >> value)
  {
    if (key == "rchar:")
    {
      return value;
    }
  }
  return -1;
}

/// One tag line of a map file in flow style (as tagMapToYaml writes it).
std::string tagLine(int id, double size, const Eigen::Vector3d& t, const Eigen::Quaterniond& q)
{
  std::ostringstream os;
  os.precision(17);
  os << "  - {id: " << id << ", size: " << size << ", position: {x: " << t.x() << ", y: " << t.y() << ", z: " << t.z()
     << "}, orientation: {x: " << q.x() << ", y: " << q.y() << ", z: " << q.z() << ", w: " << q.w() << "}}\n";
  return os.str();
}

const char* kHeader = "format: tagloc_map/1\nfamily: tag36h11\nworld_frame: map\nreference_tag: 0\ntags:\n";

/// A valid map of tags 0..n-1 (n <= 587), seeded random poses.
std::string validMap(int n, unsigned seed)
{
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> u(-5.0, 5.0), a(-M_PI, M_PI);
  std::string text = kHeader;
  for (int id = 0; id < n; ++id)
  {
    const Eigen::Isometry3d T = tagloc::fromXyzYawPitchRoll(u(rng), u(rng), u(rng), a(rng), 0.3 * a(rng), a(rng));
    text += tagLine(id, 0.224, T.translation(), tagloc::quaternionOf(T));
  }
  return text;
}

/// A map text with one tag whose fields are replaced: id 1 added after tag 0 with these values.
std::string mapWithTag(const std::string& id, const std::string& size, const std::string& position,
                       const std::string& orientation)
{
  return std::string(kHeader) + tagLine(0, 0.224, Eigen::Vector3d::Zero(), Eigen::Quaterniond::Identity()) +
         "  - {id: " + id + ", size: " + size + ", position: " + position + ", orientation: " + orientation + "}\n";
}

const char* kPosition = "{x: 1.0, y: 2.0, z: 3.0}";
const char* kOrientation = "{x: 0.0, y: 0.0, z: 0.0, w: 1.0}";
}  // namespace

TEST(TagMapLimits, EmptyTextIsRejected)
{
  for (const std::string text : {"", "\n\n", "   ", "# only a comment\n", "---\n", "~\n", "null\n"})
  {
    const std::string e = errorOf(text);
    EXPECT_TRUE(contains(e, "(top level): empty")) << "'" << text << "': " << e;
  }
}

TEST(TagMapLimits, EmptyFileIsRejectedAndNamed)
{
  const std::string path = tempDir() + "/empty.yaml";
  std::ofstream(path).close();
  tagloc::TagMap map;
  std::string error;
  EXPECT_FALSE(tagloc::loadTagMap(path, &map, &error));
  EXPECT_EQ(error.rfind(path + ": (top level): empty", 0), 0u) << error;
}

TEST(TagMapLimits, TextThatIsNotYamlIsRejected)
{
  for (const std::string text : {"tags: [", "{{{{", "]", "a: b: c", "\"unterminated", "key: 'x\n- y", "\t- 1\n"})
  {
    const std::string e = errorOf(text);
    EXPECT_FALSE(e.empty()) << text;
  }
  // Random bytes (seeded), NUL included: never a map, never an exception.
  std::mt19937 rng(7);
  for (int i = 0; i < 300; ++i)
  {
    std::string text(std::uniform_int_distribution<int>(1, 400)(rng), '\0');
    for (char& c : text)
    {
      c = static_cast<char>(std::uniform_int_distribution<int>(0, 255)(rng));
    }
    EXPECT_FALSE(errorOf(text).empty());
  }
}

TEST(TagMapLimits, NestingTenThousandDeepIsRejected)
{
  const int depth = 10000;
  const std::string flow_seq = std::string(depth, '[') + std::string(depth, ']');
  std::string flow_map;
  std::string block_seq;
  for (int i = 0; i < depth; ++i)
  {
    flow_map += "{a: ";
    block_seq += "- ";
  }
  flow_map += "1" + std::string(depth, '}');
  block_seq += "x\n";
  const std::string unclosed = std::string(depth, '[');
  // Inside an otherwise valid map, where a number is expected.
  const std::string in_map = mapWithTag("1", "0.224", "{x: " + flow_seq + ", y: 0, z: 0}", kOrientation);
  for (const std::string& text : {flow_seq, flow_map, block_seq, unclosed, in_map})
  {
    const std::string e = errorOf(text);
    EXPECT_TRUE(contains(e, "(top level): nested more than")) << e.substr(0, 300);
    EXPECT_TRUE(contains(e, "(line ")) << e.substr(0, 300);
  }
}

TEST(TagMapLimits, TextLargerThanTheLimitIsRejectedUnparsed)
{
  // 50 MB of valid YAML with a duplicate id after the 587 tags of the family.
  std::string text = validMap(587, 3);
  const std::string duplicate = tagLine(0, 0.224, Eigen::Vector3d::Zero(), Eigen::Quaterniond::Identity());
  while (text.size() < 50u * 1000 * 1000)
  {
    text += duplicate;
  }
  const std::string e = errorOf(text);
  EXPECT_EQ(e, std::string(kSource) + ": (file): " + std::to_string(text.size()) + " bytes, more than the " +
                   std::to_string(tagloc::kMaxMapFileBytes) +
                   " a map file may have (a map of 587 tags and their edges is about 265 kB)");
}

TEST(TagMapLimits, FileLargerThanTheLimitIsRejectedBeforeItIsRead)
{
  const std::string path = tempDir() + "/big.yaml";
  {
    std::ofstream out(path);
    out << validMap(587, 5);
    const std::string duplicate = tagLine(4, 0.224, Eigen::Vector3d(1, 2, 3), Eigen::Quaterniond::Identity());
    std::string chunk;
    while (chunk.size() < 1000 * 1000)
    {
      chunk += duplicate;
    }
    for (int i = 0; i < 50; ++i)
    {
      out << chunk;
    }
  }
  struct stat st;
  ASSERT_EQ(stat(path.c_str(), &st), 0);
  ASSERT_GT(st.st_size, 50 * 1000 * 1000);
  tagloc::TagMap map;
  map.world_frame = "previous";
  std::string error;
  const long long before = bytesRead();
  EXPECT_FALSE(tagloc::loadTagMap(path, &map, &error));
  const long long after = bytesRead();
  EXPECT_EQ(error, path + ": (file): " + std::to_string(st.st_size) + " bytes, more than the " +
                       std::to_string(tagloc::kMaxMapFileBytes) +
                       " a map file may have (a map of 587 tags and their edges is about 265 kB)");
  if (before >= 0)
  {
    EXPECT_LT(after - before, 64 * 1024) << "the loader read the oversized file";
  }
  EXPECT_EQ(map.world_frame, "previous");
  std::remove(path.c_str());
}

TEST(TagMapLimits, TheLimitAdmitsAFullFamilyMapAndRefusesOneByteMore)
{
  // All 587 tags and an edge from each tag to the next, padded with comments to exactly the limit.
  tagloc::TagMap full;
  ASSERT_TRUE(tagloc::tagMapFromYaml(validMap(587, 11), "gen", &full, nullptr));
  for (int id = 0; id + 1 < 587; ++id)
  {
    tagloc::MapEdge e;
    e.parent = id;
    e.child = id + 1;
    e.frames = 30;
    e.T_parent_child = tagloc::invert(full.tags.at(id).T_world_tag) * full.tags.at(id + 1).T_world_tag;
    e.translation_std = 0.00123456789;
    e.rotation_std = 0.00234567891;
    full.edges.push_back(e);
  }
  std::string text = tagloc::tagMapToYaml(full);
  // The size the error message and docs/MAP_FORMAT.md quote ("about 265 kB").
  EXPECT_NEAR(static_cast<double>(text.size()), 265e3, 10e3);
  const std::string pad = "# " + std::string(78, '.') + "\n";
  while (text.size() + pad.size() <= tagloc::kMaxMapFileBytes)
  {
    text += pad;
  }
  text += std::string(tagloc::kMaxMapFileBytes - text.size() - 1, ' ') + "\n";
  ASSERT_EQ(text.size(), tagloc::kMaxMapFileBytes);

  const std::string path = tempDir() + "/limit.yaml";
  std::ofstream(path) << text;
  tagloc::TagMap map;
  std::string error;
  ASSERT_TRUE(tagloc::loadTagMap(path, &map, &error)) << error;
  EXPECT_EQ(map.tags.size(), 587u);
  EXPECT_EQ(map.edges.size(), 586u);

  std::ofstream(path, std::ios::app) << "#";
  map.world_frame = "previous";
  EXPECT_FALSE(tagloc::loadTagMap(path, &map, &error));
  EXPECT_TRUE(contains(error, path + ": (file): " + std::to_string(tagloc::kMaxMapFileBytes + 1) + " bytes")) << error;
  EXPECT_EQ(map.world_frame, "previous");
  std::remove(path.c_str());
}

TEST(TagMapLimits, DuplicateIdAfterTheWholeFamilyIsNamedWithItsLine)
{
  std::string text = validMap(587, 13);
  text += tagLine(0, 0.224, Eigen::Vector3d(1, 1, 1), Eigen::Quaterniond::Identity());
  EXPECT_EQ(errorOf(text), std::string(kSource) + ": tags[587].id: tag 0 appears twice (line 593)");
}

TEST(TagMapLimits, SeededDuplicateIdsAreNamed)
{
  std::mt19937 rng(17);
  for (int trial = 0; trial < 40; ++trial)
  {
    const int n = std::uniform_int_distribution<int>(2, 60)(rng);
    std::vector<int> ids(n);
    for (int i = 0; i < n; ++i)
    {
      ids[i] = i;
    }
    std::shuffle(ids.begin() + 1, ids.end(), rng);  // tag 0, the reference, first
    const int second = std::uniform_int_distribution<int>(1, n - 1)(rng);
    const int first = std::uniform_int_distribution<int>(0, second - 1)(rng);
    ids[second] = ids[first];
    std::string text = kHeader;
    for (int id : ids)
    {
      text += tagLine(id, 0.2, Eigen::Vector3d(id, 0, 0), Eigen::Quaterniond::Identity());
    }
    EXPECT_EQ(errorOf(text), std::string(kSource) + ": tags[" + std::to_string(second) + "].id: tag " +
                                 std::to_string(ids[first]) + " appears twice (line " + std::to_string(second + 6) +
                                 ")");
  }
}

TEST(TagMapLimits, IdsOutsideTheFamilyAreRejected)
{
  for (const std::string& family : tagloc::knownFamilies())
  {
    const int max_id = tagloc::familyMaxId(family);
    ASSERT_GT(max_id, 0) << family;
    auto text = [&](const std::string& id)
    {
      std::string t = mapWithTag(id, "0.224", kPosition, kOrientation);
      return t.replace(t.find("tag36h11"), 8, family);
    };
    EXPECT_EQ(errorOf(text(std::to_string(max_id))), "") << family;
    const std::string range = "is outside the family's 0.." + std::to_string(max_id);
    for (const std::string& id :
         {std::to_string(max_id + 1), std::string("-1"), std::string("2147483647"), std::string("-2147483648")})
    {
      const std::string e = errorOf(text(id));
      EXPECT_TRUE(contains(e, "tags[1].id: tag id " + id + " " + range)) << e;
    }
    for (const std::string id : {"99999999999", "1.5", "0x", "[1]", "{a: 1}", "''"})
    {
      EXPECT_TRUE(contains(errorOf(text(id)), "tags[1].id: expected an integer tag id")) << family << " " << id;
    }
  }
  // Ids in the other keys that hold one.
  std::string t = mapWithTag("1", "0.224", kPosition, kOrientation);
  EXPECT_TRUE(contains(errorOf(t.replace(t.find("reference_tag: 0"), 16, "reference_tag: 587")),
                       "reference_tag: tag id 587 is outside"));
  const std::string with_edge = mapWithTag("1", "0.224", kPosition, kOrientation) +
                                "edges:\n  - {parent: 0, child: " + "587, frames: 3, position: " + kPosition +
                                ", orientation: " + kOrientation + "}\n";
  EXPECT_TRUE(contains(errorOf(with_edge), "edges[0].child: tag id 587 is outside"));
}

TEST(TagMapLimits, NonPositiveAndNonFiniteSizesAreRejected)
{
  for (const std::string size : {"0", "0.0", "-0.0", "-0.224", "-1e300", "-.inf"})
  {
    const std::string e = errorOf(mapWithTag("1", size, kPosition, kOrientation));
    EXPECT_TRUE(contains(e, "tags[1].size: must be ")) << size << ": " << e;
  }
  for (const std::string size : {".nan", ".NaN", ".inf"})
  {
    const std::string e = errorOf(mapWithTag("1", size, kPosition, kOrientation));
    EXPECT_TRUE(contains(e, "tags[1].size: must be finite")) << size << ": " << e;
  }
  for (const std::string size : {"nan", "small", "[0.2]", "''", "1e999"})
  {
    const std::string e = errorOf(mapWithTag("1", size, kPosition, kOrientation));
    EXPECT_TRUE(contains(e, "tags[1].size: expected a number")) << size << ": " << e;
  }
}

TEST(TagMapLimits, NanInEveryNumberIsRejected)
{
  const char* keys[] = {"x", "y", "z"};
  for (const char* bad : {".nan", ".inf", "-.inf"})
  {
    for (const char* key : keys)
    {
      std::string position = kPosition;
      const std::size_t at = position.find(std::string(key) + ": ") + 3;
      position.replace(at, position.find_first_of(",}", at) - at, bad);
      EXPECT_TRUE(contains(errorOf(mapWithTag("1", "0.224", position, kOrientation)),
                           std::string("tags[1].position.") + key + ": must be finite"))
          << position;
    }
    for (const char* key : {"x", "y", "z", "w"})
    {
      std::string orientation = kOrientation;
      const std::size_t at = orientation.find(std::string(key) + ": ") + 3;
      orientation.replace(at, orientation.find_first_of(",}", at) - at, bad);
      EXPECT_TRUE(contains(errorOf(mapWithTag("1", "0.224", kPosition, orientation)),
                           std::string("tags[1].orientation.") + key + ": must be finite"))
          << orientation;
    }
    for (const char* key : {"translation_std", "rotation_std"})
    {
      const std::string text = mapWithTag("1", "0.224", kPosition, kOrientation) +
                               "edges:\n  - {parent: 0, child: 1, frames: 3, position: " + kPosition +
                               ", orientation: " + kOrientation + ", " + key + ": " + bad + "}\n";
      EXPECT_TRUE(contains(errorOf(text), std::string("edges[0].") + key + ": must be finite")) << text;
    }
  }
}

TEST(TagMapLimits, ZeroAndNonUnitQuaternionsAreRejected)
{
  auto orientation = [](const Eigen::Quaterniond& q)
  {
    std::ostringstream os;
    os.precision(17);
    os << "{x: " << q.x() << ", y: " << q.y() << ", z: " << q.z() << ", w: " << q.w() << "}";
    return os.str();
  };
  EXPECT_TRUE(contains(errorOf(mapWithTag("1", "0.224", kPosition, orientation(Eigen::Quaterniond(0, 0, 0, 0)))),
                       "tags[1].orientation: not a unit quaternion (norm 0)"));
  EXPECT_TRUE(
      contains(errorOf(mapWithTag("1", "0.224", kPosition, orientation(Eigen::Quaterniond(1e300, 1e300, 0, 0)))),
               "tags[1].orientation: not a unit quaternion (norm inf)"));
  std::mt19937 rng(23);
  std::normal_distribution<double> g(0.0, 1.0);
  std::uniform_real_distribution<double> scale(0.0, 3.0);
  for (int i = 0; i < 200; ++i)
  {
    const Eigen::Quaterniond unit = Eigen::Quaterniond(g(rng), g(rng), g(rng), g(rng)).normalized();
    double s = scale(rng);
    if (std::abs(s - 1.0) <= 2e-3)
    {
      s = 1.1;
    }
    const Eigen::Quaterniond scaled(s * unit.w(), s * unit.x(), s * unit.y(), s * unit.z());
    const std::string e = errorOf(mapWithTag("1", "0.224", kPosition, orientation(scaled)));
    EXPECT_TRUE(contains(e, "tags[1].orientation: not a unit quaternion (norm ")) << s << ": " << e;
    // The unit quaternion itself (and one within the 1e-3 tolerance) is the rotation read.
    for (double within : {1.0, 1.0009, 0.9991})
    {
      const Eigen::Quaterniond q(within * unit.w(), within * unit.x(), within * unit.y(), within * unit.z());
      const Result r = parseText(mapWithTag("1", "0.224", kPosition, orientation(q)));
      ASSERT_TRUE(r.ok) << r.error;
      EXPECT_LT(tagloc::rotationAngle(r.map.tags.at(1).T_world_tag.linear().transpose() * unit.toRotationMatrix()),
                1e-9);
    }
  }
}

TEST(TagMapLimits, FilesThatAreNotRegularAreRefusedWithoutBlocking)
{
  const std::string dir = tempDir();
  const std::string fifo = dir + "/pipe.yaml";
  ASSERT_EQ(mkfifo(fifo.c_str(), 0600), 0);
  struct Case
  {
    std::string path, expect;
  };
  for (const Case& c : {Case{dir, "not a regular file (a directory)"},
                        Case{"/dev/zero", "not a regular file (a device, pipe or socket)"},
                        Case{"/dev/null", "not a regular file (a device, pipe or socket)"},
                        Case{fifo, "not a regular file (a device, pipe or socket)"}})
  {
    tagloc::TagMap map;
    map.world_frame = "previous";
    std::string error;
    EXPECT_FALSE(tagloc::loadTagMap(c.path, &map, &error));
    EXPECT_EQ(error, c.path + ": (file): " + c.expect);
    EXPECT_EQ(map.world_frame, "previous");
  }
  std::remove(fifo.c_str());
}

TEST(TagMapLimits, AFailedParseLeavesTheMapUntouched)
{
  Result good = parseText(validMap(5, 29));
  ASSERT_TRUE(good.ok) << good.error;
  const std::string before = tagloc::tagMapToYaml(good.map);
  for (const std::string& text :
       {std::string(""), validMap(5, 29) + tagLine(2, 0.1, Eigen::Vector3d::Zero(), Eigen::Quaterniond::Identity()),
        std::string(10000, '[')})
  {
    std::string error;
    EXPECT_FALSE(tagloc::tagMapFromYaml(text, kSource, &good.map, &error));
    EXPECT_EQ(tagloc::tagMapToYaml(good.map), before);
  }
}

TEST(TagMapLimits, SeededMutationsOfAValidMapNeverThrowAndRoundTripWhenAccepted)
{
  const std::string base = validMap(6, 31) + "edges:\n  - {parent: 0, child: 1, frames: 30, position: " + kPosition +
                           ", orientation: " + kOrientation + ", translation_std: 0.001, rotation_std: 0.002}\n";
  ASSERT_EQ(errorOf(base), "");
  const std::string alphabet = "{}[],:-#&*!|>'\"%@`.0123456789eE+-nN \n\tabcxyzw";
  std::mt19937 rng(37);
  int accepted = 0;
  for (int trial = 0; trial < 1500; ++trial)
  {
    std::string text = base;
    const int edits = std::uniform_int_distribution<int>(1, 4)(rng);
    for (int k = 0; k < edits && !text.empty(); ++k)
    {
      const std::size_t at = std::uniform_int_distribution<std::size_t>(0, text.size() - 1)(rng);
      const char c = alphabet[std::uniform_int_distribution<std::size_t>(0, alphabet.size() - 1)(rng)];
      switch (std::uniform_int_distribution<int>(0, 3)(rng))
      {
        case 0:
          text[at] = c;
          break;
        case 1:
          text.insert(at, 1, c);
          break;
        case 2:
          text.erase(at, std::uniform_int_distribution<std::size_t>(1, 8)(rng));
          break;
        default:
        {
          const std::size_t from = std::uniform_int_distribution<std::size_t>(0, text.size() - 1)(rng);
          text.insert(at, text.substr(from, std::uniform_int_distribution<std::size_t>(1, 60)(rng)));
        }
      }
    }
    Result r;
    ASSERT_NO_THROW(r = parseText(text));
    if (!r.ok)
    {
      EXPECT_EQ(r.error.rfind(std::string(kSource) + ": ", 0), 0u) << r.error;
      continue;
    }
    ++accepted;
    // What was accepted satisfies the rules and survives a save/load unchanged.
    ASSERT_TRUE(r.map.hasTag(r.map.reference_tag));
    for (const auto& kv : r.map.tags)
    {
      EXPECT_GT(kv.second.size, 0.0);
      EXPECT_TRUE(kv.second.T_world_tag.matrix().allFinite());
    }
    const std::string saved = tagloc::tagMapToYaml(r.map);
    const Result back = parseText(saved);
    ASSERT_TRUE(back.ok) << back.error << "\n" << saved;
    EXPECT_EQ(tagloc::tagMapToYaml(back.map), saved);
  }
  EXPECT_GT(accepted, 50);  // the mutations exercised the accepting path too
}

TEST(TagMapLimits, WorldFrameIsPrintableAsciiAndSurvivesASave)
{
  for (const std::string frame : {"map", "world frame", "a # b", "[x", "'q\"", "123", "true", "~", " lead", "-", "*a"})
  {
    Result r = parseText(validMap(2, 41));
    ASSERT_TRUE(r.ok) << r.error;
    r.map.world_frame = frame;
    const Result back = parseText(tagloc::tagMapToYaml(r.map));
    ASSERT_TRUE(back.ok) << frame << ": " << back.error;
    EXPECT_EQ(back.map.world_frame, frame);
  }
  for (const std::string frame :
       {"\"a\\x01b\"", "\"a\\nb\"", "\"tab\\there\"", "\"\\u00e9\"", "\"nul\\0\"", "\xc3\xa9"})
  {
    std::string text = validMap(2, 43);
    text.replace(text.find("world_frame: map"), 16, "world_frame: " + frame);
    EXPECT_EQ(errorOf(text),
              std::string(kSource) + ": world_frame: must be printable ASCII (a tf frame name such as map) (line 3)")
        << frame;
  }
}
