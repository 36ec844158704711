// Helpers of the db/ tests: a temporary folder per test, sample fixes, field-by-field equality,
// and a bounded wait on a condition (no sleeps to wait for readiness).
#pragma once

#include <gtest/gtest.h>
#include <stdlib.h>

#include <chrono>
#include <cmath>
#include <filesystem>
#include <functional>
#include <string>
#include <thread>

#include "core/fix.h"

namespace rtls::db::testing {

class TempDir {
 public:
  TempDir() {
    std::string pattern = (std::filesystem::temp_directory_path() / "rtls_db_XXXXXX").string();
    if (mkdtemp(pattern.data()) == nullptr) ADD_FAILURE() << "mkdtemp failed";
    path_ = pattern;
  }
  ~TempDir() {
    std::error_code ec;
    std::filesystem::remove_all(path_, ec);
  }
  std::string File(const std::string& name) const { return path_ + "/" + name; }

 private:
  std::string path_;
};

// A fix with every field set to something distinct, so a round trip that drops one shows.
inline core::Fix SampleFix(const std::string& tag, double t, int i = 0) {
  core::Fix f;
  f.tag = tag;
  f.t = t;
  f.pos = core::Vec3(12.31 + 0.1 * i, 7.02 - 0.05 * i, 0.6 + 0.001 * i);
  f.cov << 0.0009 + 1e-5 * i, 0.0001, 0.00002, 0.0001, 0.0011, -0.00003, 0.00002, -0.00003, 0.004;
  f.zone = i % 3 == 0 ? "" : "Z" + std::to_string(i % 3);
  f.anchors = 3 + i % 5;
  if (i % 2 == 1) f.rejected = {"BS4"};
  if (i % 4 == 3) f.rejected = {"BS1", "BS7"};
  f.residual = 0.021 + 0.001 * i;
  f.source = static_cast<core::FixSource>(i % 3);
  f.filtered = i % 2 == 0;
  // Every fourth an item's fix (v1.1 extension: state and level), with and without a level.
  if (i % 4 == 1) {
    f.item_state = i % 8 == 1 ? "at_rest" : "moving";
    if (i % 8 == 1) f.item_level = i % 3;
  }
  return f;
}

// Equality of every stored field (doubles exactly: storage and text must round-trip). The store and
// the text formats carry the horizontal covariance (xx, xy, yy); `full_cov` compares all of it.
inline void ExpectSameFix(const core::Fix& a, const core::Fix& b, bool full_cov = false) {
  EXPECT_EQ(a.tag, b.tag);
  EXPECT_EQ(a.t, b.t) << a.tag;
  EXPECT_EQ(a.pos.x(), b.pos.x());
  EXPECT_EQ(a.pos.y(), b.pos.y());
  EXPECT_EQ(a.pos.z(), b.pos.z());
  EXPECT_EQ(a.cov(0, 0), b.cov(0, 0));
  EXPECT_EQ(a.cov(0, 1), b.cov(0, 1));
  EXPECT_EQ(a.cov(1, 1), b.cov(1, 1));
  if (full_cov) {
    EXPECT_TRUE(a.cov == b.cov) << a.cov << "\nvs\n" << b.cov;
  }
  EXPECT_EQ(a.zone, b.zone);
  EXPECT_EQ(a.anchors, b.anchors);
  EXPECT_EQ(a.rejected, b.rejected);
  EXPECT_EQ(a.residual, b.residual);
  EXPECT_EQ(a.source, b.source);
  EXPECT_EQ(a.filtered, b.filtered);
  EXPECT_EQ(a.item_state, b.item_state) << a.tag;
  EXPECT_EQ(a.item_level, b.item_level) << a.tag;
}

// Polls `condition` until it holds or `timeout` passes; returns whether it held.
inline bool WaitFor(const std::function<bool()>& condition,
                    std::chrono::milliseconds timeout = std::chrono::seconds(10)) {
  const auto deadline = std::chrono::steady_clock::now() + timeout;
  while (!condition()) {
    if (std::chrono::steady_clock::now() > deadline) return false;
    std::this_thread::sleep_for(std::chrono::milliseconds(2));
  }
  return true;
}

}  // namespace rtls::db::testing
