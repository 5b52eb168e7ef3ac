// Measures what loadTagMap costs: CPU time, peak and remaining resident memory for a map file of a given size (all
// 587 tag36h11 tags, then edges until the size is reached, valid YAML). Not a fuzzer; built without sanitizers:
//   cmake --build build/fuzz --target map_load_cost && build/fuzz/map_load_cost 1048576
// One size per process, so that the peak resident size is this load's. See docs/MAP_FORMAT.md.
#include <sys/resource.h>
#include <unistd.h>

#include <cstdio>
#include <cstdlib>
#include <ctime>
#include <fstream>
#include <sstream>
#include <string>

#include "tagloc_localisation/tag_map.h"

namespace
{
double cpuSeconds()
{
  timespec t;
  clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &t);
  return t.tv_sec + 1e-9 * t.tv_nsec;
}

double wallSeconds()
{
  timespec t;
  clock_gettime(CLOCK_MONOTONIC, &t);
  return t.tv_sec + 1e-9 * t.tv_nsec;
}

long residentKb()
{
  std::ifstream in("/proc/self/statm");
  long pages = 0, resident = 0;
  in >> pages >> resident;
  return resident * (sysconf(_SC_PAGESIZE) / 1024);
}

long peakKb()
{
  rusage u;
  getrusage(RUSAGE_SELF, &u);
  return u.ru_maxrss;
}
}  // namespace

int main(int argc, char** argv)
{
  if (argc != 2)
  {
    std::fprintf(stderr, "usage: %s BYTES\n", argv[0]);
    return 2;
  }
  const std::size_t bytes = std::strtoull(argv[1], nullptr, 10);
  const std::string path = "/tmp/tagloc_map_load_cost." + std::to_string(getpid()) + ".yaml";
  {
    std::ofstream out(path);
    std::size_t written = 0;
    auto put = [&](const std::string& s)
    {
      out << s;
      written += s.size();
    };
    put("format: tagloc_map/1\nfamily: tag36h11\nworld_frame: map\nreference_tag: 0\ntags:\n");
    for (int id = 0; id < 587 && written < bytes; ++id)
    {
      std::ostringstream os;
      os << "  - {id: " << id << ", size: 0.224, position: {x: " << 0.25 * id << ", y: -1.5, z: 2.125}, "
         << "orientation: {x: 0.0, y: 0.0, z: 0.0, w: 1.0}}\n";
      put(os.str());
    }
    put("edges:\n");
    int i = 0;
    while (written < bytes)
    {
      std::ostringstream os;
      os << "  - {parent: " << i % 587 << ", child: " << (i + 1) % 587 << ", frames: 30, position: {x: 0.25, y: "
         << "0.0, z: 0.0}, orientation: {x: 0.0, y: 0.0, z: 0.0, w: 1.0}, translation_std: 0.00123456789, "
         << "rotation_std: 0.00234567891}\n";
      put(os.str());
      ++i;
    }
  }
  std::ifstream check(path, std::ios::ate);
  const long long size = check.tellg();
  const long before_kb = residentKb();
  tagloc::TagMap map;
  std::string error;
  const double cpu0 = cpuSeconds(), wall0 = wallSeconds();
  const bool ok = tagloc::loadTagMap(path, &map, &error);
  const double cpu = cpuSeconds() - cpu0, wall = wallSeconds() - wall0;
  const std::string outcome =
      ok ? "loaded " + std::to_string(map.tags.size()) + " tags, " + std::to_string(map.edges.size()) + " edges"
         : "refused: " + error.substr(error.find(": ") + 2);
  std::printf("%lld bytes: %s, CPU %.3f s, wall %.3f s, resident before %.1f MB, peak %.1f MB, after %.1f MB\n", size,
              outcome.c_str(), cpu, wall, before_kb / 1024.0, peakKb() / 1024.0, residentKb() / 1024.0);
  std::remove(path.c_str());
  return 0;
}
