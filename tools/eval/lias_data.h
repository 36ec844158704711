// Loader for the LIAS-CUHKSZ planar TWR recording (../shared/data/lias-planar-twr, see its README):
// the UWB rows, the motion-capture rows, and the truth of each tag interpolated to a given time.
// The evaluation tool (tools/eval/real.cc) and the LIAS replay tests read it.
#pragma once

#include <Eigen/Geometry>
#include <algorithm>
#include <array>
#include <cmath>
#include <cstdlib>
#include <fstream>
#include <limits>
#include <optional>
#include <sstream>
#include <string>
#include <vector>

#include "core/types.h"

namespace rtls::eval::lias {

using core::Vec3;

inline constexpr int kAnchors = 8;
inline constexpr int kTags = 3;
inline constexpr const char* kDynamicFastUwb =
    "lias-planar-twr/dynamic_fast/UWB_dynamic_exp_fast.csv";
inline constexpr const char* kDynamicFastMocap =
    "lias-planar-twr/dynamic_fast/motion_capture_dynamic_exp_fast_every2nd.csv";

// The first 1500 rows of one static file: the trolley at static pose 1 of the recording's own table
// (centroid x, y in m; yaw in degrees, the plain yaw of lias::Truth's flipped reading).
inline constexpr const char* kStaticPose1Uwb =
    "lias-planar-twr/static_8_14/UWB_static_exp_8_14_pos1_deg_0_first1500.csv";
inline constexpr double kStaticPose1X = -1.9298;
inline constexpr double kStaticPose1Y = -1.2368;
inline constexpr double kStaticPose1YawDeg = -0.019;

// Surveyed anchors (m), from the recording's README.
inline const std::array<Vec3, kAnchors>& Anchors() {
  static const std::array<Vec3, kAnchors> anchors = {
      Vec3(-3.4203, 3.0053, 1.0442),  Vec3(0.0016, 3.0110, 1.0446),  Vec3(3.6056, 2.9795, 1.0463),
      Vec3(3.6011, -0.0008, 1.0422),  Vec3(3.5674, -3.0087, 1.0443), Vec3(-0.0072, -2.9652, 1.0444),
      Vec3(-3.4673, -2.9587, 1.0445), Vec3(-3.4858, -0.0098, 1.0457)};
  return anchors;
}

// The tags' lever arms in the trolley (motion-capture body) frame, m.
inline const std::array<Vec3, kTags>& TagLeverArms() {
  static const std::array<Vec3, kTags> arms = {
      Vec3(-0.0689, -0.1423, 0.0011), Vec3(-0.0750, 0.1402, 0.0016), Vec3(0.2034, 0.1451, -0.0008)};
  return arms;
}

// "YYYY-mm-dd H:MM:SS.fff" -> seconds since that day's midnight (the runs do not cross midnight).
// NaN when it does not parse.
inline double ParseTime(const std::string& s) {
  const auto space = s.find(' ');
  if (space == std::string::npos) return std::numeric_limits<double>::quiet_NaN();
  int h = 0, m = 0;
  double sec = 0.0;
  char c1 = 0, c2 = 0;
  std::istringstream in(s.substr(space + 1));
  if (!(in >> h >> c1 >> m >> c2 >> sec) || c1 != ':' || c2 != ':') {
    return std::numeric_limits<double>::quiet_NaN();
  }
  return h * 3600.0 + m * 60.0 + sec;
}

inline std::vector<std::string> SplitCsv(const std::string& line) {
  std::vector<std::string> cells;
  std::string cell;
  std::istringstream in(line);
  while (std::getline(in, cell, ',')) cells.push_back(cell);
  if (!line.empty() && line.back() == ',') cells.emplace_back();
  return cells;
}

struct UwbRow {
  double t = 0.0;                          // s since midnight
  std::array<double, kAnchors * kTags> d;  // m; NaN where the cell was empty
  // The row ended in empty cells (a whole number of anchors' triples): its values are all NaN.
  // In dynamic_fast all 30 empty cells are such rows, 10 rows of 21 values and 3 empty cells, and
  // in every one the 21 values are anchors 1-7 shifted left (anchor 0 did not answer): they match
  // the neighbouring rows to 0.3-0.8 m summed over 21 values when read so, and are off by 25-33 m
  // read in place, where they gave 2D fixes up to 2 m off. Which anchor is missing cannot be told
  // from a row alone, so the row is not used.
  bool shifted = false;
  double Range(int anchor, int tag) const {
    return d[static_cast<std::size_t>(anchor * kTags + tag)];
  }
};

// Rows in file order; empty when the file cannot be read.
inline std::vector<UwbRow> LoadUwb(const std::string& path) {
  std::vector<UwbRow> rows;
  std::ifstream in(path);
  std::string line;
  while (std::getline(in, line)) {
    if (!line.empty() && line.back() == '\r') line.pop_back();
    const auto cells = SplitCsv(line);
    if (cells.empty()) continue;
    UwbRow row;
    row.t = ParseTime(cells[0]);
    if (!std::isfinite(row.t)) continue;
    for (std::size_t k = 0; k < row.d.size(); ++k) {
      const std::string& c = k + 1 < cells.size() ? cells[k + 1] : std::string();
      char* end = nullptr;
      const double v = c.empty() ? 0.0 : std::strtod(c.c_str(), &end);
      row.d[k] = (c.empty() || end == c.c_str()) ? std::numeric_limits<double>::quiet_NaN() : v;
    }
    std::size_t trailing = 0;
    while (trailing < row.d.size() && std::isnan(row.d[row.d.size() - 1 - trailing])) ++trailing;
    if (trailing > 0 && trailing < row.d.size() && trailing % kTags == 0) {
      row.shifted = true;
      row.d.fill(std::numeric_limits<double>::quiet_NaN());
    }
    rows.push_back(row);
  }
  return rows;
}

// How the 4 rotation columns give the body-to-world rotation. The recording's README reads them as
// (qw, qx, qy, qz) (kWxyz). Through the run columns 1 and 4 stay within +-0.02 while 2 and 3 trace
// the unit circle: read as (qw, qx, qy, qz) that is a 180 deg turn about a horizontal axis, i.e.
// the motion capture's rigid-body frame is upside down (z down) relative to the frame the tags'
// coordinates are given in. kWxyzBodyFlipped composes the README's reading with a 180 deg turn
// about the body x axis: world = centroid + q * Rx(pi) * lever arm, a plain yaw of 2 atan2(col3,
// col2). kXyzw reads them as (qx, qy, qz, qw), which turns the trolley about a tilting axis.
// lias_replay_test measures all three against the ranges: the flipped reading fits by far the best.
enum class QuatOrder { kXyzw, kWxyz, kWxyzBodyFlipped };

struct MocapRow {
  double t = 0.0;
  Vec3 centroid = Vec3::Zero();
  std::array<double, 4> q{};  // the 4 columns as written
};

inline std::vector<MocapRow> LoadMocap(const std::string& path) {
  std::vector<MocapRow> rows;
  std::ifstream in(path);
  std::string line;
  while (std::getline(in, line)) {
    if (!line.empty() && line.back() == '\r') line.pop_back();
    const auto cells = SplitCsv(line);
    if (cells.size() < 8) continue;
    MocapRow row;
    row.t = ParseTime(cells[0]);
    if (!std::isfinite(row.t)) continue;  // the header
    double v[7];
    bool ok = true;
    for (int k = 0; k < 7; ++k) {
      char* end = nullptr;
      v[k] = std::strtod(cells[static_cast<std::size_t>(k + 1)].c_str(), &end);
      ok = ok && end != cells[static_cast<std::size_t>(k + 1)].c_str();
    }
    if (!ok) continue;
    row.centroid = Vec3(v[0], v[1], v[2]);
    row.q = {v[3], v[4], v[5], v[6]};
    rows.push_back(row);
  }
  return rows;
}

// Tag positions from the motion capture at any time inside it: centroid interpolated linearly,
// orientation by slerp, then centroid + R * lever arm.
class Truth {
 public:
  Truth(std::vector<MocapRow> rows, QuatOrder order) : rows_(std::move(rows)) {
    for (const auto& r : rows_) {
      Eigen::Quaterniond q = order == QuatOrder::kXyzw
                                 ? Eigen::Quaterniond(r.q[3], r.q[0], r.q[1], r.q[2])
                                 : Eigen::Quaterniond(r.q[0], r.q[1], r.q[2], r.q[3]);
      q.normalize();
      if (order == QuatOrder::kWxyzBodyFlipped) q = q * Eigen::Quaterniond(0.0, 1.0, 0.0, 0.0);
      quats_.push_back(q);
    }
  }

  bool empty() const { return rows_.empty(); }
  double begin_time() const { return rows_.front().t; }
  double end_time() const { return rows_.back().t; }

  // nullopt outside the capture or across a gap longer than `max_gap` s.
  std::optional<Vec3> TagAt(double t, int tag, double max_gap = 0.1) const {
    if (rows_.size() < 2 || t < rows_.front().t || t > rows_.back().t) return std::nullopt;
    const auto it = std::lower_bound(rows_.begin(), rows_.end(), t,
                                     [](const MocapRow& r, double x) { return r.t < x; });
    std::size_t hi = static_cast<std::size_t>(it - rows_.begin());
    if (hi == 0) hi = 1;
    const std::size_t lo = hi - 1;
    const double dt = rows_[hi].t - rows_[lo].t;
    if (dt > max_gap || dt <= 0.0) return std::nullopt;
    const double f = (t - rows_[lo].t) / dt;
    const Vec3 c = (1.0 - f) * rows_[lo].centroid + f * rows_[hi].centroid;
    const Eigen::Quaterniond q = quats_[lo].slerp(f, quats_[hi]);
    return c + q * TagLeverArms()[static_cast<std::size_t>(tag)];
  }

 private:
  std::vector<MocapRow> rows_;
  std::vector<Eigen::Quaterniond> quats_;
};

}  // namespace rtls::eval::lias
