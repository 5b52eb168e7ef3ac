/**
 * @file proc_cpu.h
 * @brief The benchmarks' CPU figure of a process tree, from /proc (Linux): user + system time of a process and every
 * descendant, all threads; and, per process, the scheduler's run time and wakeups (what an idle process pays).
 */
#pragma once

#include <dirent.h>
#include <unistd.h>

#include <cstdlib>
#include <fstream>
#include <map>
#include <sstream>
#include <string>
#include <vector>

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

/// `root` and every descendant (pids), from /proc.
inline std::vector<int> treePids(int root)
{
  std::map<int, int> parent;
  DIR* dir = opendir("/proc");
  if (!dir)
  {
    return {};
  }
  while (dirent* e = readdir(dir))
  {
    const int pid = std::atoi(e->d_name);
    double c = 0.0;
    int ppid = 0;
    if (pid > 0 && readProcessStat(pid, &c, &ppid))
    {
      parent[pid] = ppid;
    }
  }
  closedir(dir);
  std::vector<int> out;
  for (const auto& entry : parent)
  {
    for (int p = entry.first, depth = 0; p > 0 && depth < 64; ++depth)
    {
      if (p == root)
      {
        out.push_back(entry.first);
        break;
      }
      const auto it = parent.find(p);
      p = it == parent.end() ? 0 : it->second;
    }
  }
  return out;
}

/// CPU seconds (user + system, all threads) of `root` and every descendant, from /proc.
inline double treeCpuSeconds(int root)
{
  double total = 0.0;
  for (int pid : treePids(root))
  {
    total += processCpuSeconds(pid);
  }
  return total;
}

/// The scheduler's account of one process, summed over its threads: run time (s, /proc/<pid>/task/*/schedstat, exact
/// where utime + stime count 10 ms ticks) and voluntary context switches (the times a thread went to sleep: its
/// wakeups).
struct RunAccount
{
  double run_seconds = 0.0;
  long wakeups = 0;
};

inline RunAccount processRunAccount(int pid)
{
  RunAccount account;
  const std::string tasks = "/proc/" + std::to_string(pid) + "/task/";
  DIR* dir = opendir(tasks.c_str());
  if (!dir)
  {
    return account;
  }
  while (dirent* e = readdir(dir))
  {
    if (e->d_name[0] == '.')
    {
      continue;
    }
    const std::string task = tasks + e->d_name;
    double run_ns = 0.0;
    if (std::ifstream(task + "/schedstat") >> run_ns)
    {
      account.run_seconds += run_ns * 1e-9;
    }
    std::ifstream status(task + "/status");
    std::string line;
    while (std::getline(status, line))
    {
      if (line.rfind("voluntary_ctxt_switches:", 0) == 0)
      {
        account.wakeups += std::atol(line.c_str() + 24);
      }
    }
  }
  closedir(dir);
  return account;
}

/// What a process is, from its command line: the program's name and its first argument, the interpreter left out
/// ("roslaunch tagloc_bringup", "nodelet manager", "static_transform_publisher 0").
inline std::string processName(int pid)
{
  std::ifstream f("/proc/" + std::to_string(pid) + "/cmdline");
  std::vector<std::string> args;
  std::string arg;
  while (std::getline(f, arg, '\0'))
  {
    args.push_back(arg.substr(arg.rfind('/') + 1));
  }
  if (!args.empty() && args[0].rfind("python", 0) == 0)
  {
    args.erase(args.begin());
  }
  if (args.empty())
  {
    return "pid " + std::to_string(pid);
  }
  return args.size() > 1 ? args[0] + " " + args[1] : args[0];
}

}  // namespace bench
}  // namespace tagloc
