#include <gtest/gtest.h>
#include <sys/resource.h>
#include <sys/stat.h>
#include <unistd.h>

#include <csignal>
#include <cstdlib>
#include <fstream>
#include <random>
#include <sstream>

#include "tagloc_localisation/se3.h"
#include "tagloc_localisation/tag_map.h"

namespace
{
std::string readFile(const std::string& path)
{
  std::ifstream in(path);
  std::ostringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

void writeFile(const std::string& path, const std::string& text)
{
  std::ofstream out(path);
  out << text;
}

std::string tempDir()
{
  char tmpl[] = "/tmp/tagloc_map_test.XXXXXX";
  const char* d = mkdtemp(tmpl);
  return d ? d : "/tmp";
}

int countFiles(const std::string& dir)
{
  const std::string cmd = "ls -A " + dir + " | wc -l";
  FILE* p = popen(cmd.c_str(), "r");
  int n = -1;
  if (p && fscanf(p, "%d", &n) != 1)
  {
    n = -1;
  }
  if (p)
  {
    pclose(p);
  }
  return n;
}

tagloc::TagMap sampleMap()
{
  tagloc::TagMap map;
  map.family = "tag36h11";
  map.world_frame = "map";
  map.reference_tag = 0;
  std::mt19937 rng(41);
  std::uniform_real_distribution<double> u(-3, 3), a(-M_PI, M_PI);
  for (int id : {0, 1, 2, 7, 586})
  {
    tagloc::MapTag t;
    t.id = id;
    t.size = id == 7 ? 0.15 : 0.224;
    t.T_world_tag = id == 0 ? Eigen::Isometry3d::Identity()
                            : tagloc::fromXyzYawPitchRoll(u(rng), u(rng), u(rng), a(rng), 0.4, a(rng));
    map.tags[id] = t;
  }
  for (auto [p, c] : std::vector<std::pair<int, int>>{{0, 1}, {1, 2}, {2, 7}, {7, 586}})
  {
    tagloc::MapEdge e;
    e.parent = p;
    e.child = c;
    e.frames = 30;
    e.T_parent_child = tagloc::invert(map.tags[p].T_world_tag) * map.tags[c].T_world_tag;
    e.translation_std = 0.0012;
    e.rotation_std = 0.0021;
    map.edges.push_back(e);
  }
  return map;
}

/// The error for a map text, or "" when it parses.
std::string errorOf(const std::string& text)
{
  tagloc::TagMap map;
  std::string error;
  const bool ok = tagloc::tagMapFromYaml(text, "/maps/m.yaml", &map, &error);
  return ok ? "" : error;
}

const char* kValid = R"(format: tagloc_map/1
family: tag36h11
world_frame: map
reference_tag: 0
tags:
  - id: 0
    size: 0.224
    position: {x: 0.0, y: 0.0, z: 0.0}
    orientation: {x: 0.0, y: 0.0, z: 0.0, w: 1.0}
  - id: 1
    size: 0.224
    position: {x: 1.0, y: 2.0, z: 3.0}
    orientation: {x: 0.0, y: 0.0, z: 0.7071067811865476, w: 0.7071067811865476}
edges:
  - {parent: 0, child: 1, frames: 30, position: {x: 1.0, y: 2.0, z: 3.0}, orientation: {x: 0, y: 0, z: 0.7071067811865476, w: 0.7071067811865476}}
)";

std::string replaced(const std::string& from, const std::string& to)
{
  std::string s = kValid;
  const auto pos = s.find(from);
  EXPECT_NE(pos, std::string::npos) << from;
  return s.replace(pos, from.size(), to);
}
}  // namespace

TEST(TagMap, ValidTextParses)
{
  tagloc::TagMap map;
  std::string error;
  ASSERT_TRUE(tagloc::tagMapFromYaml(kValid, "m.yaml", &map, &error)) << error;
  ASSERT_EQ(map.tags.size(), 2u);
  EXPECT_NEAR(map.tags.at(1).T_world_tag.translation().y(), 2.0, 1e-12);
  EXPECT_LT((map.tags.at(1).T_world_tag.linear() * Eigen::Vector3d::UnitX() - Eigen::Vector3d::UnitY()).norm(), 1e-12);
  ASSERT_EQ(map.edges.size(), 1u);
  EXPECT_EQ(map.edges[0].frames, 30u);
}

TEST(TagMap, SaveThenLoadIsIdentity)
{
  const std::string dir = tempDir();
  const std::string path = dir + "/map.yaml";
  const tagloc::TagMap map = sampleMap();
  std::string error;
  ASSERT_TRUE(tagloc::saveTagMap(path, map, &error)) << error;
  tagloc::TagMap back;
  ASSERT_TRUE(tagloc::loadTagMap(path, &back, &error)) << error;
  EXPECT_EQ(back.family, map.family);
  EXPECT_EQ(back.world_frame, map.world_frame);
  EXPECT_EQ(back.reference_tag, map.reference_tag);
  ASSERT_EQ(back.tags.size(), map.tags.size());
  for (const auto& kv : map.tags)
  {
    const auto& b = back.tags.at(kv.first);
    EXPECT_EQ(b.id, kv.first);
    EXPECT_DOUBLE_EQ(b.size, kv.second.size);
    EXPECT_LT((b.T_world_tag.translation() - kv.second.T_world_tag.translation()).norm(), 1e-10);
    EXPECT_LT(tagloc::rotationDistance(b.T_world_tag, kv.second.T_world_tag), 1e-10);
  }
  ASSERT_EQ(back.edges.size(), map.edges.size());
  for (std::size_t i = 0; i < map.edges.size(); ++i)
  {
    EXPECT_EQ(back.edges[i].parent, map.edges[i].parent);
    EXPECT_EQ(back.edges[i].child, map.edges[i].child);
    EXPECT_EQ(back.edges[i].frames, map.edges[i].frames);
    EXPECT_LT((back.edges[i].T_parent_child.translation() - map.edges[i].T_parent_child.translation()).norm(), 1e-10);
    EXPECT_NEAR(back.edges[i].translation_std, map.edges[i].translation_std, 1e-15);
  }
  // Saving what was loaded gives the same text.
  EXPECT_EQ(tagloc::tagMapToYaml(back), readFile(path));
  // The file starts with the schema comment.
  EXPECT_EQ(readFile(path).rfind("# tagloc map", 0), 0u);
}

TEST(TagMap, UnknownKeysAreIgnored)
{
  const std::string text = std::string(kValid) + "comment: made by hand\nextra: {a: 1}\n";
  EXPECT_EQ(errorOf(text), "");
  EXPECT_EQ(errorOf(replaced("    size: 0.224\n    position: {x: 1.0",
                             "    colour: red\n    size: 0.224\n    position: {x: 1.0")),
            "");
}

struct BadCase
{
  std::string from, to, expect;
};

TEST(TagMap, EachErrorNamesFileKeyAndProblem)
{
  const std::vector<BadCase> cases = {
      {"format: tagloc_map/1", "format: tagloc_map/2", "format: 'tagloc_map/2' is not supported"},
      {"format: tagloc_map/1\n", "", "format: missing"},
      {"family: tag36h11", "family: tag99h1", "family: unknown tag family 'tag99h1'"},
      {"world_frame: map", "world_frame: ''", "world_frame: must not be empty"},
      {"reference_tag: 0", "reference_tag: 5", "reference_tag: tag 5 is not among the tags"},
      {"reference_tag: 0", "reference_tag: zero", "reference_tag: expected an integer tag id, got 'zero'"},
      {"  - id: 1\n", "  - id: 0\n", "tags[1].id: tag 0 appears twice"},
      {"  - id: 1\n", "  - id: 600\n", "tags[1].id: tag id 600 is outside the family's 0..586"},
      {"  - id: 1\n", "  - id: -1\n", "tags[1].id: tag id -1 is outside"},
      {"  - id: 1\n    size: 0.224", "  - id: 1\n    size: 0", "tags[1].size: must be > 0 metres"},
      {"  - id: 1\n    size: 0.224", "  - id: 1\n    size: big", "tags[1].size: expected a number, got 'big'"},
      {"  - id: 1\n    size: 0.224\n", "  - id: 1\n", "tags[1].size: missing"},
      {"position: {x: 1.0, y: 2.0, z: 3.0}\n    orientation", "position: [1, 2, 3]\n    orientation",
       "tags[1].position: expected a map {x, y, z}"},
      {"position: {x: 1.0, y: 2.0, z: 3.0}\n    orientation", "position: {x: 1.0, y: 2.0}\n    orientation",
       "tags[1].position.z: missing"},
      {"position: {x: 1.0, y: 2.0, z: 3.0}\n    orientation", "position: {x: .nan, y: 2.0, z: 3.0}\n    orientation",
       "tags[1].position.x: must be finite"},
      {"orientation: {x: 0.0, y: 0.0, z: 0.7071067811865476, w: 0.7071067811865476}\nedges",
       "orientation: {x: 0.0, y: 0.0, z: 0.5, w: 0.5}\nedges",
       "tags[1].orientation: not a unit quaternion (norm 0.707"},
      {"edges:\n  - {parent: 0, child: 1,", "edges:\n  - {parent: 1, child: 1,",
       "edges[0]: parent and child are the same tag"},
      {"frames: 30", "frames: -2", "edges[0].frames: must be >= 0"},
      {"edges:\n  - {parent: 0, child: 1,", "edges:\n  - {child: 1,", "edges[0].parent: missing"},
      {"edges:\n  - {parent", "edges: 3\nx:\n  - {parent", "edges: expected a list"},
  };
  for (const auto& c : cases)
  {
    const std::string e = errorOf(replaced(c.from, c.to));
    EXPECT_EQ(e.rfind("/maps/m.yaml: ", 0), 0u) << e;
    EXPECT_NE(e.find(c.expect), std::string::npos) << "expected '" << c.expect << "' in: " << e;
  }
}

TEST(TagMap, StructuralErrors)
{
  EXPECT_NE(errorOf("tags: [").find("/maps/m.yaml: not valid YAML"), std::string::npos);
  EXPECT_NE(errorOf("- 1\n- 2\n").find("(top level): expected a map"), std::string::npos);
  EXPECT_NE(errorOf("format: tagloc_map/1\nfamily: tag36h11\nworld_frame: map\nreference_tag: 0\ntags: []\n")
                .find("tags: expected a non-empty list"),
            std::string::npos);
  EXPECT_NE(
      errorOf("format: tagloc_map/1\nfamily: tag36h11\nworld_frame: map\nreference_tag: 0\n").find("tags: missing"),
      std::string::npos);
}

TEST(TagMap, LineNumbersAreReported)
{
  const std::string e = errorOf(replaced("  - id: 1\n    size: 0.224", "  - id: 1\n    size: big"));
  EXPECT_NE(e.find("(line 11)"), std::string::npos) << e;
}

TEST(TagMap, MissingFileIsNamed)
{
  tagloc::TagMap map;
  std::string error;
  EXPECT_FALSE(tagloc::loadTagMap("/nonexistent/dir/map.yaml", &map, &error));
  EXPECT_NE(error.find("/nonexistent/dir/map.yaml"), std::string::npos);
  EXPECT_NE(error.find("No such file"), std::string::npos) << error;
}

TEST(TagMap, InterruptedSaveLeavesTheOldFile)
{
  const std::string dir = tempDir();
  const std::string path = dir + "/map.yaml";
  writeFile(path, "old contents\n");
  std::string error;
  EXPECT_FALSE(tagloc::writeFileAtomically(path, "new contents\n", &error, [] { return false; }));
  EXPECT_NE(error.find("interrupted"), std::string::npos);
  EXPECT_EQ(readFile(path), "old contents\n");
  EXPECT_EQ(countFiles(dir), 1) << "the temporary file was not removed";
  // Without the interruption the file is replaced.
  EXPECT_TRUE(tagloc::writeFileAtomically(path, "new contents\n", &error)) << error;
  EXPECT_EQ(readFile(path), "new contents\n");
  EXPECT_EQ(countFiles(dir), 1);
}

TEST(TagMap, TemporaryFileIsCompleteBeforeTheRename)
{
  const std::string dir = tempDir();
  const std::string path = dir + "/map.yaml";
  const std::string big(1 << 20, 'x');
  std::string seen;
  ASSERT_TRUE(tagloc::writeFileAtomically(path, big, nullptr,
                                          [&]
                                          {
                                            // The old file is still absent, the temporary holds everything.
                                            seen = readFile(path);
                                            const std::string cmd = "cat " + dir + "/map.yaml.tmp.* | wc -c";
                                            FILE* p = popen(cmd.c_str(), "r");
                                            long n = 0;
                                            if (p && fscanf(p, "%ld", &n) == 1)
                                            {
                                              seen += std::to_string(n);
                                            }
                                            if (p)
                                            {
                                              pclose(p);
                                            }
                                            return true;
                                          }));
  EXPECT_EQ(seen, std::to_string(big.size()));
  EXPECT_EQ(readFile(path).size(), big.size());
}

TEST(TagMap, UnwritableFolderFailsAndKeepsTheOldFile)
{
  // The save goes to the very path of the old file, in a folder where no temporary file can be created: read-only
  // for a normal user; for root (whom permissions do not stop) a file name so long that the temporary name next to
  // it exceeds NAME_MAX, which fails the same way.
  const std::string dir = tempDir();
  const bool root = ::geteuid() == 0;
  const std::string path = dir + "/" + (root ? std::string(250, 'm') : std::string("map.yaml"));
  writeFile(path, "old\n");
  ASSERT_EQ(readFile(path), "old\n");
  if (!root)
  {
    ASSERT_EQ(::chmod(dir.c_str(), 0500), 0);
  }
  std::string error;
  EXPECT_FALSE(tagloc::saveTagMap(path, sampleMap(), &error));
  EXPECT_NE(error.find("cannot create a temporary file in " + dir), std::string::npos) << error;
  EXPECT_EQ(readFile(path), "old\n");
  EXPECT_EQ(countFiles(dir), 1);
  ::chmod(dir.c_str(), 0700);
  EXPECT_FALSE(tagloc::saveTagMap("", sampleMap(), &error));
  // The same path is writable again: the save replaces the old file (so the checks above can tell).
  if (!root)
  {
    ASSERT_TRUE(tagloc::saveTagMap(path, sampleMap(), &error)) << error;
    EXPECT_NE(readFile(path), "old\n");
  }
}

TEST(TagMap, FailedWriteKeepsTheOldFile)
{
  // A write that fails half-way (file size limit, as on a full disk): the old file at that path stays as it was and
  // no temporary file is left behind.
  const std::string dir = tempDir();
  const std::string path = dir + "/map.yaml";
  writeFile(path, "old\n");
  struct rlimit saved;
  ASSERT_EQ(::getrlimit(RLIMIT_FSIZE, &saved), 0);
  const auto previous_handler = std::signal(SIGXFSZ, SIG_IGN);
  struct rlimit small = saved;
  small.rlim_cur = 64;  // bytes, less than any map
  ASSERT_EQ(::setrlimit(RLIMIT_FSIZE, &small), 0);
  std::string error;
  const bool saved_ok = tagloc::saveTagMap(path, sampleMap(), &error);
  ::setrlimit(RLIMIT_FSIZE, &saved);
  std::signal(SIGXFSZ, previous_handler);
  EXPECT_FALSE(saved_ok);
  EXPECT_NE(error.find("write failed"), std::string::npos) << error;
  EXPECT_EQ(readFile(path), "old\n");
  EXPECT_EQ(countFiles(dir), 1);
  ASSERT_TRUE(tagloc::saveTagMap(path, sampleMap(), &error)) << error;  // without the limit it is replaced
  EXPECT_NE(readFile(path), "old\n");
}

TEST(TagMapGravity, MapsWithoutGravityStayAsTheyWere)
{
  tagloc::TagMap map;
  std::string error;
  ASSERT_TRUE(tagloc::tagMapFromYaml(kValid, "m.yaml", &map, &error)) << error;
  EXPECT_FALSE(map.gravity);
  EXPECT_FALSE(map.reference_depth);
  const std::string text = tagloc::tagMapToYaml(sampleMap());
  EXPECT_EQ(text.find("\ngravity"), std::string::npos) << text;
  EXPECT_EQ(text.find("\nreference_depth"), std::string::npos) << text;
}

TEST(TagMapGravity, SaveThenLoadKeepsGravityAndDepth)
{
  std::mt19937 rng(43);
  std::normal_distribution<double> n(0.0, 1.0);
  const std::string dir = tempDir();
  for (int trial = 0; trial < 20; ++trial)
  {
    tagloc::TagMap map = sampleMap();
    tagloc::MapGravity g;
    g.down = Eigen::Vector3d(n(rng), n(rng), n(rng)).normalized();
    g.sigma = 0.001 + 0.01 * std::abs(n(rng));
    g.frames = static_cast<unsigned>(trial * 37);
    map.gravity = g;
    if (trial % 2 == 0)
    {
      map.reference_depth = tagloc::MapDepth{3.0 * n(rng), 0.02 + 0.01 * std::abs(n(rng))};
    }
    const std::string path = dir + "/gravity.yaml";
    std::string error;
    ASSERT_TRUE(tagloc::saveTagMap(path, map, &error)) << error;
    tagloc::TagMap back;
    ASSERT_TRUE(tagloc::loadTagMap(path, &back, &error)) << error;
    ASSERT_TRUE(back.gravity);
    EXPECT_LT((back.gravity->down - g.down).norm(), 1e-11);
    EXPECT_NEAR(back.gravity->sigma, g.sigma, 1e-11 * g.sigma);  // 12 significant digits
    EXPECT_EQ(back.gravity->frames, g.frames);
    ASSERT_EQ(back.reference_depth.has_value(), map.reference_depth.has_value());
    if (map.reference_depth)
    {
      EXPECT_NEAR(back.reference_depth->depth, map.reference_depth->depth, 1e-11);
      EXPECT_NEAR(back.reference_depth->sigma, map.reference_depth->sigma, 1e-11 * map.reference_depth->sigma);
    }
    EXPECT_EQ(tagloc::tagMapToYaml(back), readFile(path));
  }
}

TEST(TagMapGravity, TheInterfaceExampleParsesWithDefaults)
{
  // gravity alone, as a map written by hand gives it: unit, default sigma, frames unknown.
  tagloc::TagMap map;
  std::string error;
  const std::string text = std::string(kValid) + "gravity: {x: 0.0, y: 0.0, z: -1.0}\n";
  ASSERT_TRUE(tagloc::tagMapFromYaml(text, "m.yaml", &map, &error)) << error;
  ASSERT_TRUE(map.gravity);
  EXPECT_LT((map.gravity->down - Eigen::Vector3d(0, 0, -1)).norm(), 1e-15);
  EXPECT_DOUBLE_EQ(map.gravity->sigma, tagloc::kDefaultGravitySigma);
  EXPECT_EQ(map.gravity->frames, 0u);
  EXPECT_FALSE(map.reference_depth);
  ASSERT_TRUE(tagloc::tagMapFromYaml(text + "reference_depth: 2.5\n", "m.yaml", &map, &error)) << error;
  ASSERT_TRUE(map.reference_depth);
  EXPECT_DOUBLE_EQ(map.reference_depth->depth, 2.5);
  EXPECT_DOUBLE_EQ(map.reference_depth->sigma, tagloc::kDefaultReferenceDepthSigma);
}

TEST(TagMapGravity, ANearUnitGravityIsNormalised)
{
  tagloc::TagMap map;
  std::string error;
  const std::string text = std::string(kValid) + "gravity: {x: 0.006, y: 0.0, z: -1.004}\n";
  ASSERT_TRUE(tagloc::tagMapFromYaml(text, "m.yaml", &map, &error)) << error;
  ASSERT_TRUE(map.gravity);
  EXPECT_NEAR(map.gravity->down.norm(), 1.0, 1e-15);
  EXPECT_LT((map.gravity->down - Eigen::Vector3d(0.006, 0.0, -1.004).normalized()).norm(), 1e-15);
}

TEST(TagMapGravity, BadGravityIsRefusedWithItsKey)
{
  const std::string base = kValid;
  const std::vector<std::pair<std::string, std::string>> cases = {
      {"gravity: {x: 0, y: 0, z: 0}\n", "gravity: not a unit vector (norm 0"},
      {"gravity: {x: 0, y: 0, z: -9.81}\n", "gravity: not a unit vector (norm 9.81"},
      {"gravity: {x: 0, y: 0, z: -0.9}\n", "gravity: not a unit vector (norm 0.9"},
      {"gravity: {x: .nan, y: 0, z: -1}\n", "gravity.x: must be finite"},
      {"gravity: {x: 0, y: .inf, z: -1}\n", "gravity.y: must be finite"},
      {"gravity: {x: 0, y: 0}\n", "gravity.z: missing"},
      {"gravity: [0, 0, -1]\n", "gravity: expected a map {x, y, z}"},
      {"gravity: {x: 0, y: 0, z: down}\n", "gravity.z: expected a number, got 'down'"},
      {"gravity: {x: 0, y: 0, z: -1}\ngravity_sigma: 0\n", "gravity_sigma: must be > 0 and < 1 (radians)"},
      {"gravity: {x: 0, y: 0, z: -1}\ngravity_sigma: .nan\n", "gravity_sigma: must be finite"},
      {"gravity: {x: 0, y: 0, z: -1}\ngravity_frames: -3\n", "gravity_frames: must be >= 0"},
      {"gravity_sigma: 0.01\n", "gravity_sigma: given without gravity"},
      {"reference_depth: 2.0\n", "reference_depth: needs gravity"},
      {"gravity: {x: 0, y: 0, z: -1}\nreference_depth: .inf\n", "reference_depth: must be finite"},
      {"gravity: {x: 0, y: 0, z: -1}\nreference_depth: 1\nreference_depth_sigma: -1\n",
       "reference_depth_sigma: must be > 0 (metres)"},
      {"gravity: {x: 0, y: 0, z: -1}\nreference_depth_sigma: 0.1\n", "reference_depth_sigma: given without"},
  };
  for (const auto& [extra, expect] : cases)
  {
    tagloc::TagMap map;
    map.world_frame = "previous";
    std::string error;
    EXPECT_FALSE(tagloc::tagMapFromYaml(base + extra, "/maps/m.yaml", &map, &error)) << extra;
    EXPECT_EQ(error.rfind("/maps/m.yaml: ", 0), 0u) << error;
    EXPECT_NE(error.find(expect), std::string::npos) << "expected '" << expect << "' in: " << error;
    EXPECT_EQ(map.world_frame, "previous");
  }
}
