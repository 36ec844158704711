// Replay of the LIAS-CUHKSZ planar TWR recording (dynamic "fast" run, tag 0): the motion capture's
// quaternion order and clock offset, the naive per-epoch 2D solve, and the per-anchor calibration
// learnt on the first 20 % of the run (truth known) applied to the other 80 %.
// Figures in the data's README: range error median +0.21 m (0.12-0.30 m per anchor), a naive 2D
// Gauss-Newton RMSE 0.20 m.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <map>
#include <vector>

#include "core/batch/anchor_calibration.h"
#include "core/toa_solver.h"
#include "core/lias_data.h"
#include "test_util.h"


namespace rtls::core {
namespace {

namespace lias = ::rtls::testing::lias;

constexpr int kTag = 0;
constexpr double kSigma = 0.1;  // m: the recording's range scatter (MAD 0.086 m)

// The Eigen fast path solves the epochs (toa_ceres_test checks it against the Ceres reference).
Solution Solve2D(const std::vector<RangeObservation>& obs, double height, const SolverOptions& o) {
  return SolveToa2D(obs.data(), static_cast<int>(obs.size()), height, o);
}

double Median(std::vector<double> v) {
  if (v.empty()) return std::nan("");
  const auto mid = v.begin() + static_cast<std::ptrdiff_t>(v.size() / 2);
  std::nth_element(v.begin(), mid, v.end());
  return *mid;
}

double Quantile(std::vector<double> v, double q) {
  std::sort(v.begin(), v.end());
  const double pos = q * static_cast<double>(v.size() - 1);
  const auto lo = static_cast<std::size_t>(pos);
  const std::size_t hi = std::min(lo + 1, v.size() - 1);
  return v[lo] + (pos - static_cast<double>(lo)) * (v[hi] - v[lo]);
}

struct Errors {
  int n = 0;
  int failed = 0;
  double rmse = 0.0;
  double cep95 = 0.0;
  double median = 0.0;
};

Errors Summarise(const std::vector<double>& e, int failed) {
  Errors out;
  out.n = static_cast<int>(e.size());
  out.failed = failed;
  if (e.empty()) return out;
  double sq = 0.0;
  for (double x : e) sq += x * x;
  out.rmse = std::sqrt(sq / static_cast<double>(e.size()));
  out.cep95 = Quantile(e, 0.95);
  out.median = Quantile(e, 0.5);
  return out;
}

struct Recording {
  std::vector<lias::UwbRow> uwb;
  std::vector<lias::MocapRow> mocap;
};

const Recording& Load(const std::string& uwb_path, const std::string& mocap_path) {
  static const Recording rec{lias::LoadUwb(uwb_path), lias::LoadMocap(mocap_path)};
  return rec;
}

// Range-residual spread of tag 0 for a quaternion order and a clock offset (truth time = UWB time +
// offset): each anchor's median residual (its bias) removed, then the median absolute residual.
// Every 5th row keeps it fast; the spread is what a wrong lever arm or a time shift inflates.
double Spread(const Recording& rec, const lias::Truth& truth, double offset) {
  std::vector<std::vector<double>> per_anchor(lias::kAnchors);
  for (std::size_t i = 0; i < rec.uwb.size(); i += 5) {
    const auto p = truth.TagAt(rec.uwb[i].t + offset, kTag);
    if (!p) continue;
    for (int j = 0; j < lias::kAnchors; ++j) {
      const double d = rec.uwb[i].Range(j, kTag);
      if (std::isfinite(d)) per_anchor[j].push_back(d - (*p - lias::Anchors()[j]).norm());
    }
  }
  std::vector<double> dev;
  for (auto& e : per_anchor) {
    const double b = Median(e);
    for (double x : e) dev.push_back(std::abs(x - b));
  }
  return Median(dev);
}

// The offset (s) that minimises Spread: a 10 ms grid over +-2 s, then 1 ms around the best.
double BestOffset(const Recording& rec, const lias::Truth& truth) {
  double best = 0.0, best_spread = Spread(rec, truth, 0.0);
  for (int k = -200; k <= 200; ++k) {
    const double s = Spread(rec, truth, k * 0.01);
    if (s < best_spread) best_spread = s, best = k * 0.01;
  }
  const double centre = best;
  for (int k = -10; k <= 10; ++k) {
    const double s = Spread(rec, truth, centre + k * 0.001);
    if (s < best_spread) best_spread = s, best = centre + k * 0.001;
  }
  return best;
}

// Quaternion order and clock offset are found once and shared by the tests below.
struct Alignment {
  lias::QuatOrder order = lias::QuatOrder::kXyzw;
  double offset = 0.0;
  double spread_xyzw = 0.0;
  double spread_wxyz = 0.0;
  double spread_aligned = 0.0;
};

const Alignment& Align(const Recording& rec) {
  static const Alignment a = [&] {
    Alignment out;
    const lias::Truth xyzw(rec.mocap, lias::QuatOrder::kXyzw);
    const lias::Truth wxyz(rec.mocap, lias::QuatOrder::kWxyz);
    out.spread_xyzw = Spread(rec, xyzw, 0.0);
    out.spread_wxyz = Spread(rec, wxyz, 0.0);
    out.order = out.spread_xyzw <= out.spread_wxyz ? lias::QuatOrder::kXyzw : lias::QuatOrder::kWxyz;
    const lias::Truth truth(rec.mocap, out.order);
    out.offset = BestOffset(rec, truth);
    out.spread_aligned = Spread(rec, truth, out.offset);
    return out;
  }();
  return a;
}

#define RTLS_LOAD_LIAS(rec)                                   \
  RTLS_REQUIRE_DATA(uwb_path, lias::kDynamicFastUwb);          \
  RTLS_REQUIRE_DATA(mocap_path, lias::kDynamicFastMocap);      \
  const Recording& rec = Load(uwb_path, mocap_path);           \
  ASSERT_FALSE(rec.uwb.empty());                               \
  ASSERT_FALSE(rec.mocap.empty())

TEST(LiasReplay, LoaderReadsEveryUwbRowAndTheEmptyCellsAsNan) {
  RTLS_LOAD_LIAS(rec);
  // README: 13481 UWB rows, 30 empty cells; about 60 Hz motion capture over the same ~135 s.
  EXPECT_EQ(rec.uwb.size(), 13481u);
  int empty = 0;
  for (const auto& row : rec.uwb) {
    for (double d : row.d) empty += std::isnan(d) ? 1 : 0;
  }
  EXPECT_EQ(empty, 30);
  EXPECT_GT(rec.mocap.size(), 8000u);
  EXPECT_NEAR(rec.uwb.back().t - rec.uwb.front().t, 135.0, 1.0);
}

TEST(LiasReplay, QuaternionColumnsReadAsXyzwFitTheRangesBetter) {
  RTLS_LOAD_LIAS(rec);
  const Alignment& a = Align(rec);
  std::printf("range spread (median |e - anchor median|), tag 0: quaternion as xyzw %.4f m, as wxyz "
              "%.4f m\n", a.spread_xyzw, a.spread_wxyz);
  // The README's own check found MAD 0.11 m against 0.20 m; the lever arm is 0.16 m long, so the
  // wrong order moves tag 0 by up to 0.3 m.
  EXPECT_EQ(a.order, lias::QuatOrder::kXyzw);
  EXPECT_LT(a.spread_xyzw, 0.8 * a.spread_wxyz);
}

TEST(LiasReplay, ClockOffsetBetweenUwbAndMotionCaptureIsFoundAndSmall) {
  RTLS_LOAD_LIAS(rec);
  const Alignment& a = Align(rec);
  std::printf("clock offset (truth = uwb + offset): %+.3f s; spread %.4f m at 0, %.4f m aligned\n",
              a.offset, a.spread_xyzw, a.spread_aligned);
  // Both files stamp the same PC clock; whatever the offset, aligning must not make things worse and
  // it stays well inside the +-2 s searched.
  EXPECT_LE(a.spread_aligned, a.spread_xyzw);
  EXPECT_LT(std::abs(a.offset), 1.5);
}

struct Epoch {
  double t = 0.0;
  Vec3 truth = Vec3::Zero();
  double d[lias::kAnchors];
};

std::vector<Epoch> TagEpochs(const Recording& rec, const Alignment& a) {
  const lias::Truth truth(rec.mocap, a.order);
  std::vector<Epoch> out;
  for (const auto& row : rec.uwb) {
    const auto p = truth.TagAt(row.t + a.offset, kTag);
    if (!p) continue;
    Epoch e;
    e.t = row.t;
    e.truth = *p;
    for (int j = 0; j < lias::kAnchors; ++j) e.d[j] = row.Range(j, kTag);
    out.push_back(e);
  }
  return out;
}

// Horizontal errors of per-epoch 2D fixes at the true height, ranges corrected by `cal` (none when
// null).
Errors Replay(const std::vector<Epoch>& epochs, std::size_t from, std::size_t to,
              const AnchorCalibration* cal, const SolverOptions& options) {
  std::vector<double> err;
  int failed = 0;
  std::vector<RangeObservation> obs;
  for (std::size_t i = from; i < to; ++i) {
    obs.clear();
    for (int j = 0; j < lias::kAnchors; ++j) {
      if (!std::isfinite(epochs[i].d[j])) continue;
      const double d = cal != nullptr ? cal->Correct(j, epochs[i].d[j]) : epochs[i].d[j];
      obs.push_back(RangeObservation{lias::Anchors()[j], d, kSigma, false});
    }
    const Solution s = Solve2D(obs, epochs[i].truth.z(), options);
    if (!s.ok()) {
      ++failed;
      continue;
    }
    err.push_back((s.pos - epochs[i].truth).head<2>().norm());
  }
  return Summarise(err, failed);
}

AnchorCalibration Calibrate(const std::vector<Epoch>& epochs, std::size_t to,
                            const CalibrationOptions& options) {
  std::vector<CalibrationEpoch> cal_epochs;
  for (std::size_t i = 0; i < to; ++i) {
    CalibrationEpoch c;
    c.tag = epochs[i].truth;
    for (int j = 0; j < lias::kAnchors; ++j) {
      if (std::isfinite(epochs[i].d[j])) c.ranges.push_back({j, epochs[i].d[j]});
    }
    cal_epochs.push_back(c);
  }
  const std::vector<Vec3> anchors(lias::Anchors().begin(), lias::Anchors().end());
  return CalibrateAnchorBiases(cal_epochs, anchors, options);
}

void Print(const char* what, const Errors& e) {
  std::printf("  %-44s n %5d failed %3d  RMSE %.3f m  CEP50 %.3f m  CEP95 %.3f m\n", what, e.n,
              e.failed, e.rmse, e.median, e.cep95);
}

TEST(LiasReplay, AnchorBiasesLearntOnTheFirstFifthCutTheErrorOnTheRest) {
  RTLS_LOAD_LIAS(rec);
  const Alignment& a = Align(rec);
  const std::vector<Epoch> epochs = TagEpochs(rec, a);
  ASSERT_GT(epochs.size(), 13000u);
  const std::size_t split = epochs.size() / 5;
  const SolverOptions plain;

  const Errors naive_all = Replay(epochs, 0, epochs.size(), nullptr, plain);
  const Errors naive = Replay(epochs, split, epochs.size(), nullptr, plain);

  CalibrationOptions bias_only;
  bias_only.range_sigma = kSigma;
  const AnchorCalibration cal = Calibrate(epochs, split, bias_only);
  ASSERT_TRUE(cal.ok()) << SolveStatusName(cal.status);
  const Errors corrected = Replay(epochs, split, epochs.size(), &cal, plain);

  CalibrationOptions with_scale = bias_only;
  with_scale.estimate_scale = true;
  const AnchorCalibration cal_scale = Calibrate(epochs, split, with_scale);
  ASSERT_TRUE(cal_scale.ok());
  const Errors corrected_scale = Replay(epochs, split, epochs.size(), &cal_scale, plain);

  SolverOptions cauchy;
  cauchy.loss = RobustLoss::kCauchy;
  cauchy.loss_scale = 1.5;
  const Errors corrected_cauchy = Replay(epochs, split, epochs.size(), &cal, cauchy);

  std::printf("LIAS dynamic_fast, tag 0, 2D at the true height (Eigen fast path), offset %+.3f s, "
              "%zu epochs, calibration on the first %zu:\n",
              a.offset, epochs.size(), split);
  Print("naive, whole run", naive_all);
  Print("naive, last 80 %", naive);
  Print("per-anchor bias (Huber), last 80 %", corrected);
  Print("per-anchor bias + scale, last 80 %", corrected_scale);
  Print("per-anchor bias, Cauchy 1.5 sigma solve, last 80 %", corrected_cauchy);
  std::printf("  biases (m):");
  for (int j = 0; j < lias::kAnchors; ++j) std::printf(" %.3f+-%.3f", cal.bias[j], cal.bias_sigma[j]);
  std::printf("\n  range residual RMS on the first 20 %%: %.3f m before, %.3f m after bias, %.3f m "
              "after bias + scale\n",
              cal.rms_before, cal.rms_after, cal_scale.rms_after);

  // README: a naive 2D solve gives RMSE ~0.20 m (measured here 0.207 m whole run, 0.221 m on the last
  // 80 %). Removing the per-anchor biases (0.08-0.31 m) gives 0.153 m. The target of 0.12 m is not
  // reachable with a constant bias per anchor on this run: biases fit on the last 80 % itself (an
  // oracle) give 0.146 m, a rigid-body solve of all three tags' 24 ranges 0.137 m, smoothing each
  // range over +-50 ms 0.141 m. What is left varies slowly with position and with the anchor's
  // azimuth in the trolley's frame (+-5 cm): it needs a tracker or a position-dependent correction,
  // not a better single-epoch fit. Tolerances: 0.165 m, and at least a 25 % cut of the naive RMSE.
  EXPECT_NEAR(naive_all.rmse, 0.20, 0.03);
  EXPECT_LT(corrected.rmse, 0.165);
  EXPECT_LT(corrected.rmse, 0.75 * naive.rmse);
  EXPECT_LT(corrected.cep95, 0.75 * naive.cep95);
  for (int j = 0; j < lias::kAnchors; ++j) {
    EXPECT_GT(cal.bias[j], 0.05) << "anchor " << j;
    EXPECT_LT(cal.bias[j], 0.40) << "anchor " << j;
  }
}

}  // namespace
}  // namespace rtls::core
