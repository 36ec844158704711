// Helpers shared by the tests: where the real recordings are, and a skip when they are absent.
#pragma once

#include <sys/stat.h>

#include <cstdlib>
#include <string>

namespace rtls::testing {

// ../shared/data beside the checkout, or $RTLS_DATA_DIR where set.
inline std::string DataDir() {
  if (const char* env = std::getenv("RTLS_DATA_DIR")) return env;
  return std::string(RTLS_SHARED_DIR) + "/data";
}

// The full path of a recording's file, or "" when it is not on this machine.
inline std::string DataFile(const std::string& relative) {
  const std::string path = DataDir() + "/" + relative;
  struct stat st {};
  return stat(path.c_str(), &st) == 0 ? path : std::string();
}

// A file of the repository (config/, tests/data/ ...).
inline std::string SourceFile(const std::string& relative) {
  return std::string(RTLS_SOURCE_DIR) + "/" + relative;
}

}  // namespace rtls::testing

// Skips the test with a message naming the missing recording.
#define RTLS_REQUIRE_DATA(var, relative)                                                          \
  const std::string var = ::rtls::testing::DataFile(relative);                                    \
  if (var.empty()) {                                                                              \
    GTEST_SKIP() << "recording " << relative << " not found under " << ::rtls::testing::DataDir() \
                 << " (set RTLS_DATA_DIR); skipping";                                             \
  }
