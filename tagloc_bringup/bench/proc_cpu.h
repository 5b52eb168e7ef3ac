/**
 * @file proc_cpu.h
 * @brief The benchmarks' CPU figure of a process tree, from /proc (Linux): user + system time of a process and every
 * descendant, all threads.
 */
#pragma once

#include <dirent.h>
#include <unistd.h>

#include <cstdlib>
#include <fstream>
#include <map>
#include <sstream>
#include <string>

namespace tagloc
{
namespace bench
{
/// CPU seconds (user + system, all threads) and the parent of one process, from /proc/<pid>/stat; false when it
/// cannot be read (gone, or not a process).
inline bool readProcessStat(int pid, double* cpu_seconds, int* ppid)
{
  std::ifstream f("/proc/" + std::to_string(pid) + "/stat");
  std::string line;
  if (!std::getline(f, line))
  {
    return false;
  }
  // comm may hold spaces: fields after the last ')'
  const std::size_t close = line.rfind(')');
  if (close == std::string::npos || close + 2 > line.size())
  {
    return false;
  }
  std::istringstream rest(line.substr(close + 2));
  std::string state, skip;
  rest >> state >> *ppid;
  for (int i = 0; i < 9; ++i)
  {
    rest >> skip;  // pgrp session tty_nr tpgid flags minflt cminflt majflt cmajflt
  }
  double utime = 0, stime = 0;
  rest >> utime >> stime;
  *cpu_seconds = (utime + stime) / static_cast<double>(sysconf(_SC_CLK_TCK));
  return static_cast<bool>(rest);
}

/// CPU seconds (user + system, all threads) of one process (0 when it cannot be read).
inline double processCpuSeconds(int pid)
{
  double cpu = 0.0;
  int ppid = 0;
  return readProcessStat(pid, &cpu, &ppid) ? cpu : 0.0;
}

/// CPU seconds (user + system, all threads) of `root` and every descendant, from /proc.
inline double treeCpuSeconds(int root)
{
  std::map<int, int> parent;
  std::map<int, double> cpu;
  DIR* dir = opendir("/proc");
  if (!dir)
  {
    return 0.0;
  }
  while (dirent* e = readdir(dir))
  {
    const int pid = std::atoi(e->d_name);
    double c = 0.0;
    int ppid = 0;
    if (pid > 0 && readProcessStat(pid, &c, &ppid))
    {
      parent[pid] = ppid;
      cpu[pid] = c;
    }
  }
  closedir(dir);
  double total = 0.0;
  for (const auto& [pid, c] : cpu)
  {
    for (int p = pid, depth = 0; p > 0 && depth < 64; ++depth)
    {
      if (p == root)
      {
        total += c;
        break;
      }
      const auto it = parent.find(p);
      p = it == parent.end() ? 0 : it->second;
    }
  }
  return total;
}

}  // namespace bench
}  // namespace tagloc
