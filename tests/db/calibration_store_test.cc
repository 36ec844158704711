// The online calibration's state kept in the server's SQLite file (db/calibration_store.h): saved
// and loaded back whole, the history written incrementally and trimmed with the anchor's, a new
// start's history replacing the old one, and beside the track store's tables in one file.
#include "db/calibration_store.h"

#include <gtest/gtest.h>

#include <string>
#include <vector>

#include "db/anchor_range_store.h"
#include "db_test_util.h"

namespace rtls::db {
namespace {

using testing::TempDir;

core::SavedAnchorCalibration Anchor(const std::string& id, double t0, int points) {
  core::SavedAnchorCalibration s;
  s.anchor = id;
  s.x = 1.25;
  s.y = -2.5;
  s.z = 3.0;
  s.site_bias = 0.01;
  s.state.weight = 95.5;
  s.state.mean = 0.1234567;
  s.state.m2 = 0.042;
  s.state.samples = 100 + points;
  s.state.gated = 3;
  s.state.last_t = t0 + points;
  s.state.next_history_t = t0 + points + 1.0;
  for (int i = 0; i < points; ++i) {
    s.state.history.push_back({t0 + i, 0.1 + 0.001 * i, 0.01, 10 * i});
  }
  return s;
}

TEST(CalibrationStore, SavesAndLoadsEveryFigureAndTheHistory) {
  TempDir dir;
  const std::string path = dir.File("rtls.db");
  {
    CalibrationStore store(path);
    EXPECT_TRUE(store.Load().empty());
    store.Save({Anchor("BS1", 1000.0, 5), Anchor("BS2", 2000.0, 0)});
  }
  CalibrationStore store(path);
  const auto loaded = store.Load();
  ASSERT_EQ(loaded.size(), 2u);
  const core::SavedAnchorCalibration& a = loaded[0];
  EXPECT_EQ(a.anchor, "BS1");
  EXPECT_EQ(a.x, 1.25);
  EXPECT_EQ(a.y, -2.5);
  EXPECT_EQ(a.site_bias, 0.01);
  EXPECT_EQ(a.state.weight, 95.5);
  EXPECT_EQ(a.state.mean, 0.1234567);
  EXPECT_EQ(a.state.m2, 0.042);
  EXPECT_EQ(a.state.samples, 105);
  EXPECT_EQ(a.state.gated, 3);
  EXPECT_EQ(a.state.last_t, 1005.0);
  EXPECT_EQ(a.state.next_history_t, 1006.0);
  ASSERT_EQ(a.state.history.size(), 5u);
  EXPECT_EQ(a.state.history[3].t, 1003.0);
  EXPECT_EQ(a.state.history[3].bias, 0.1 + 0.001 * 3);  // to the bit
  EXPECT_EQ(a.state.history[3].samples, 30);
  EXPECT_TRUE(loaded[1].state.history.empty());
}

TEST(CalibrationStore, TheHistoryFollowsTheAnchorsAndANewStartReplacesIt) {
  TempDir dir;
  CalibrationStore store(dir.File("rtls.db"));
  store.Save({Anchor("BS1", 1000.0, 10)});
  // Later: the oldest 4 points fell out (history_len), 6 new ones came.
  core::SavedAnchorCalibration later = Anchor("BS1", 1000.0, 16);
  later.state.history.erase(later.state.history.begin(), later.state.history.begin() + 4);
  store.Save({later});
  auto loaded = store.Load();
  ASSERT_EQ(loaded.size(), 1u);
  ASSERT_EQ(loaded[0].state.history.size(), 12u);
  EXPECT_EQ(loaded[0].state.history.front().t, 1004.0);
  EXPECT_EQ(loaded[0].state.history.back().t, 1015.0);
  EXPECT_EQ(loaded[0].state.samples, 116);
  // The anchor moved and learnt again from scratch: a history older than the stored newest point
  // is a new start; the old points go.
  core::SavedAnchorCalibration fresh = Anchor("BS1", 900.0, 3);
  fresh.x = 7.0;
  store.Save({fresh});
  loaded = store.Load();
  ASSERT_EQ(loaded[0].state.history.size(), 3u);
  EXPECT_EQ(loaded[0].state.history.front().t, 900.0);
  EXPECT_EQ(loaded[0].x, 7.0);
}

TEST(CalibrationStore, SharesTheFileWithTheAnchorRanges) {
  TempDir dir;
  const std::string path = dir.File("rtls.db");
  AnchorRangeStore ranges(path);
  CalibrationStore calibration(path);
  core::AnchorRangeReport r;
  r.anchor = "BS1";
  r.t = 5.0;
  r.ranges.push_back({"BS2", 20.0});
  ranges.Append({r}, 5.0);
  calibration.Save({Anchor("BS1", 1.0, 2)});
  EXPECT_EQ(ranges.Count(), 1);
  EXPECT_EQ(calibration.Load().size(), 1u);
}

}  // namespace
}  // namespace rtls::db
