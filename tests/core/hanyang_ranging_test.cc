// Replay of the Hanyang static ranging files (../shared/data/hanyang-outdoor-twr/static, README
// there): raw DW1000 intervals rtd_init (initiator round trip) and rtd_resp (responder reply delay)
// in 32-bit-truncated ticks, and the device's clock-offset-corrected `Distance`.
// Single-sided TWR's drift error is Db (eA - eB) / 2 (ranging.h), so (ss - Distance) / (c Db / 2)
// is the relative crystal offset. The README (measured when the data was cut) gives 0.17 m (10 m)
// to 0.21 m (30 m) with Db ~ 1.128 ms: about 1 ppm. Recomputed here: LOS 2/10/30/60 m give
// 0.157/0.167/0.203/0.128 m (0.93/0.99/1.20/0.75 ppm), NLOS 10/30 m -0.104/-0.106 m (-0.6 ppm,
// recorded on another day): the offset follows the session's clocks, not the distance.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <fstream>
#include <sstream>
#include <string>
#include <vector>

#include "core/ranging.h"
#include "test_util.h"

namespace rtls::core {
namespace {

struct Row {
  double distance = 0.0;  // the device's corrected distance, m
  double rtd_init = 0.0;  // ticks
  double rtd_resp = 0.0;  // ticks
};

std::vector<std::string> SplitCsv(const std::string& line) {
  std::vector<std::string> out;
  std::stringstream ss(line);
  std::string cell;
  while (std::getline(ss, cell, ',')) out.push_back(cell);
  return out;
}

// The measurement rows (the summary rows at the end have no anchor_id).
std::vector<Row> ReadRows(const std::string& path) {
  std::vector<Row> rows;
  std::ifstream in(path);
  std::string line;
  if (!std::getline(in, line)) return rows;
  const std::vector<std::string> header = SplitCsv(line);
  int i_dist = -1, i_init = -1, i_resp = -1, i_anchor = -1;
  for (size_t k = 0; k < header.size(); ++k) {
    const int kk = static_cast<int>(k);
    if (header[k] == "Distance") i_dist = kk;
    if (header[k] == "rtd_init") i_init = kk;
    if (header[k] == "rtd_resp") i_resp = kk;
    if (header[k].rfind("anchor_id", 0) == 0) i_anchor = kk;
  }
  if (i_dist < 0 || i_init < 0 || i_resp < 0 || i_anchor < 0) return rows;
  while (std::getline(in, line)) {
    const std::vector<std::string> cells = SplitCsv(line);
    if (static_cast<int>(cells.size()) <= i_anchor ||
        cells[static_cast<size_t>(i_anchor)].empty() ||
        cells[static_cast<size_t>(i_anchor)] == "\r") {
      continue;
    }
    Row r;
    r.distance = std::stod(cells[static_cast<size_t>(i_dist)]);
    r.rtd_init = std::stod(cells[static_cast<size_t>(i_init)]);
    r.rtd_resp = std::stod(cells[static_cast<size_t>(i_resp)]);
    rows.push_back(r);
  }
  return rows;
}

struct FileOffset {
  int rows = 0;
  double offset = 0.0;       // mean of ss - Distance, m
  double offset_sd = 0.0;    // its spread over the rows, m
  double reply_delay = 0.0;  // mean Db, s
  double ppm = 0.0;          // implied eA - eB, 1e-6
  double distance = 0.0;     // mean Distance, m
};

FileOffset Analyse(const std::string& path) {
  FileOffset f;
  double s = 0.0, s2 = 0.0, sdb = 0.0, sd = 0.0;
  for (const Row& r : ReadRows(path)) {
    TwrExchange x;
    x.unit = TimeUnit::kDwTicks;
    x.ra = r.rtd_init;
    x.db = r.rtd_resp;
    const TwrRange range = ComputeTwrRange(x, TwrFormula::kSingleSided);
    if (!range.ok()) continue;
    const double diff = range.distance - r.distance;
    s += diff;
    s2 += diff * diff;
    sdb += r.rtd_resp * kDwTickSeconds;
    sd += r.distance;
    ++f.rows;
  }
  if (f.rows < 2) return f;
  f.offset = s / f.rows;
  f.offset_sd = std::sqrt(std::max(0.0, s2 / f.rows - f.offset * f.offset));
  f.reply_delay = sdb / f.rows;
  f.distance = sd / f.rows;
  // offset = c * Db * (eA - eB) / 2 (the ToF * eA term is 30 m * 1 ppm = 30 um: ignored).
  f.ppm = f.offset / (kSpeedOfLight * 0.5 * f.reply_delay) * 1e6;
  return f;
}

TEST(HanyangRanging, SingleSidedOffsetImpliesAboutOnePpmOfCrystalOffset) {
  for (const char* name : {"LOS_height_100.0cm_10m.csv", "LOS_height_100.0cm_30m.csv",
                           "LOS_height_100.0cm_2m.csv", "LOS_height_100.0cm_60m.csv",
                           "NLOS_height_100.0cm_10m.csv", "NLOS_height_100.0cm_30m.csv"}) {
    RTLS_REQUIRE_DATA(path, std::string("hanyang-outdoor-twr/static/") + name);
    const FileOffset f = Analyse(path);
    std::printf("%-28s rows %d  ss - Distance %+.4f m (sd %.4f)  Db %.4f ms  -> %+.3f ppm\n", name,
                f.rows, f.offset, f.offset_sd, f.reply_delay * 1e3, f.ppm);
    ASSERT_GE(f.rows, 80) << name;  // ~90 rows a file, 6 summary rows skipped
    // Reply delay ~1.128 ms (README).
    EXPECT_NEAR(f.reply_delay, 1.128e-3, 0.01e-3) << name;
    // A DW1000 crystal pair within a few ppm of each other (README: about 1 ppm).
    EXPECT_GT(std::abs(f.ppm), 0.3) << name;
    EXPECT_LT(std::abs(f.ppm), 3.0) << name;
    // Row by row the difference is steady (about 1 cm): a clock effect, not ranging noise.
    EXPECT_LT(f.offset_sd, 0.03) << name;
  }
}

TEST(HanyangRanging, LosOffsetScalesWithTheReplyDelayNotTheDistance) {
  RTLS_REQUIRE_DATA(p10, "hanyang-outdoor-twr/static/LOS_height_100.0cm_10m.csv");
  RTLS_REQUIRE_DATA(p30, "hanyang-outdoor-twr/static/LOS_height_100.0cm_30m.csv");
  const FileOffset f10 = Analyse(p10);
  const FileOffset f30 = Analyse(p30);
  // README: 0.17 m at 10 m and 0.21 m at 30 m.
  EXPECT_NEAR(f10.offset, 0.17, 0.03);
  EXPECT_NEAR(f30.offset, 0.21, 0.03);
  // Same reply delay in both files, so a drift offset stays about equal (ratio 1.22 here) while
  // the distance triples: an error proportional to distance would give a ratio of ~3.
  const double ratio = f30.offset / f10.offset;
  const double distance_ratio = f30.distance / f10.distance;
  EXPECT_NEAR(f30.reply_delay / f10.reply_delay, 1.0, 1e-3);
  EXPECT_GT(ratio, 0.67);
  EXPECT_LT(ratio, 1.5);
  EXPECT_GT(distance_ratio, 2.8);
  // Per unit of reply delay the two agree within 25 % (0.99 vs 1.20 ppm).
  EXPECT_NEAR(f30.ppm / f10.ppm, 1.0, 0.25);
}

}  // namespace
}  // namespace rtls::core
