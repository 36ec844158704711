#include "tools/load/proc_stats.h"

#include <dirent.h>
#include <sys/stat.h>
#include <unistd.h>

#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <fstream>
#include <sstream>

namespace rtls::load {
namespace {

std::string ReadAll(const std::string& path) {
  std::ifstream in(path);
  if (!in) return "";
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

// utime + stime (fields 14 and 15) of a /proc/.../stat text; the name (field 2) is in parentheses
// and may hold spaces, so fields are counted after the last ')'.
bool ParseStat(const std::string& text, double* cpu_s, std::string* name) {
  const std::size_t open = text.find('(');
  const std::size_t close = text.rfind(')');
  if (open == std::string::npos || close == std::string::npos || close < open) return false;
  if (name != nullptr) *name = text.substr(open + 1, close - open - 1);
  std::istringstream rest(text.substr(close + 2));
  std::string field;
  long long utime = 0, stime = 0;
  // After ')': field 3 (state) is the first; utime is field 14, stime 15.
  for (int i = 3; i <= 15 && rest >> field; ++i) {
    if (i == 14) utime = std::atoll(field.c_str());
    if (i == 15) stime = std::atoll(field.c_str());
  }
  *cpu_s = static_cast<double>(utime + stime) / static_cast<double>(sysconf(_SC_CLK_TCK));
  return true;
}

std::int64_t StatusKb(const std::string& status, const char* key) {
  const std::size_t at = status.find(key);
  if (at == std::string::npos) return 0;
  return std::atoll(status.c_str() + at + std::strlen(key));
}

// Inodes of the sockets listening on `port` in a /proc/net/tcp{,6} table.
void ListeningInodes(const std::string& table, int port, std::vector<std::string>* inodes) {
  std::istringstream in(ReadAll(table));
  std::string line;
  std::getline(in, line);  // header
  char want[8];
  std::snprintf(want, sizeof want, ":%04X", port);
  while (std::getline(in, line)) {
    std::istringstream f(line);
    std::string sl, local, remote, state, queues, timer, retr, uid, timeout, inode;
    if (!(f >> sl >> local >> remote >> state >> queues >> timer >> retr >> uid >> timeout >>
          inode))
      continue;
    if (state != "0A") continue;  // TCP_LISTEN
    const std::size_t colon = local.rfind(':');
    if (colon == std::string::npos || local.substr(colon) != want) continue;
    inodes->push_back("socket:[" + inode + "]");
  }
}

}  // namespace

ProcSample SampleProcess(int pid) {
  ProcSample s;
  const std::string base = "/proc/" + std::to_string(pid);
  const std::string stat = ReadAll(base + "/stat");
  if (stat.empty() || !ParseStat(stat, &s.cpu_s, nullptr)) return s;
  const std::string status = ReadAll(base + "/status");
  s.rss_bytes = StatusKb(status, "VmRSS:") * 1024;
  s.hwm_bytes = StatusKb(status, "VmHWM:") * 1024;
  s.anon_bytes = StatusKb(status, "RssAnon:") * 1024;
  s.file_bytes = StatusKb(status, "RssFile:") * 1024;
  s.ok = true;
  return s;
}

std::vector<ThreadCpu> SampleThreads(int pid) {
  std::vector<ThreadCpu> out;
  const std::string base = "/proc/" + std::to_string(pid) + "/task";
  DIR* dir = opendir(base.c_str());
  if (dir == nullptr) return out;
  while (dirent* e = readdir(dir)) {
    if (e->d_name[0] < '0' || e->d_name[0] > '9') continue;
    ThreadCpu t;
    t.tid = std::atoi(e->d_name);
    if (ParseStat(ReadAll(base + "/" + e->d_name + "/stat"), &t.cpu_s, &t.name)) out.push_back(t);
  }
  closedir(dir);
  return out;
}

int FindListeningPid(int port) {
  std::vector<std::string> inodes;
  ListeningInodes("/proc/net/tcp", port, &inodes);
  ListeningInodes("/proc/net/tcp6", port, &inodes);
  if (inodes.empty()) return 0;
  DIR* proc = opendir("/proc");
  if (proc == nullptr) return 0;
  int found = 0;
  while (found == 0) {
    dirent* e = readdir(proc);
    if (e == nullptr) break;
    if (e->d_name[0] < '0' || e->d_name[0] > '9') continue;
    const std::string fd_dir = std::string("/proc/") + e->d_name + "/fd";
    DIR* fds = opendir(fd_dir.c_str());
    if (fds == nullptr) continue;
    while (dirent* f = readdir(fds)) {
      char link[128];
      const std::string path = fd_dir + "/" + f->d_name;
      const ssize_t n = readlink(path.c_str(), link, sizeof link - 1);
      if (n <= 0) continue;
      link[n] = '\0';
      for (const std::string& inode : inodes) {
        if (inode == link) found = std::atoi(e->d_name);
      }
      if (found != 0) break;
    }
    closedir(fds);
  }
  closedir(proc);
  return found;
}

std::int64_t FileSize(const std::string& path) {
  struct stat st {};
  if (stat(path.c_str(), &st) != 0) return 0;
  return static_cast<std::int64_t>(st.st_size);
}

}  // namespace rtls::load
