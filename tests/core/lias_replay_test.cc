// Replay of the LIAS-CUHKSZ planar TWR recording (dynamic "fast" run, tag 0): the motion capture's
// quaternion reading and clock offset (both chosen on the first 20 % of the run), the naive
// per-epoch 2D solve, and the per-anchor calibration learnt on the first 20 % (truth known) applied
// to the other 80 %, per epoch and through the causal tracker; and the Engine's online calibration
// learnt from the static recording's tags as reference tags, applied to the dynamic run. Figures in
// the data's README: range error median +0.21 m (0.12-0.30 m per anchor), a naive 2D Gauss-Newton
// RMSE 0.20 m.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <map>
#include <vector>

#include "core/batch/anchor_calibration.h"
#include "core/engine.h"
#include "core/toa_solver.h"
#include "core/tracker.h"
#include "test_util.h"
#include "tools/eval/lias_data.h"

namespace rtls::core {
namespace {

namespace lias = ::rtls::eval::lias;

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
  double max = 0.0;
  int beyond_half_metre = 0;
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
  for (double x : e) {
    out.max = std::max(out.max, x);
    out.beyond_half_metre += x > 0.5 ? 1 : 0;
  }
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

// Range-residual spread of a tag (0 unless told) over the UWB rows [0, to) for a truth (quaternion
// reading) and a clock offset (truth time = UWB time + offset): each anchor's median residual (its
// bias) removed, then the median absolute residual. Every 5th row keeps it fast; the spread is what
// a wrong lever arm or a time shift inflates.
double Spread(const Recording& rec, const lias::Truth& truth, double offset, std::size_t to,
              int tag = kTag) {
  std::vector<std::vector<double>> per_anchor(lias::kAnchors);
  for (std::size_t i = 0; i < std::min(to, rec.uwb.size()); i += 5) {
    const auto p = truth.TagAt(rec.uwb[i].t + offset, tag);
    if (!p) continue;
    for (int j = 0; j < lias::kAnchors; ++j) {
      const double d = rec.uwb[i].Range(j, tag);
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

// The offset (s) that minimises Spread over rows [0, to): a 10 ms grid over +-2 s, then 1 ms around
// the best.
double BestOffset(const Recording& rec, const lias::Truth& truth, std::size_t to, int tag = kTag) {
  double best = 0.0, best_spread = Spread(rec, truth, 0.0, to, tag);
  for (int k = -200; k <= 200; ++k) {
    const double s = Spread(rec, truth, k * 0.01, to, tag);
    if (s < best_spread) best_spread = s, best = k * 0.01;
  }
  const double centre = best;
  for (int k = -10; k <= 10; ++k) {
    const double s = Spread(rec, truth, centre + k * 0.001, to, tag);
    if (s < best_spread) best_spread = s, best = centre + k * 0.001;
  }
  return best;
}

// Quaternion reading and clock offset, both chosen on the calibration part (the first 20 % of the
// UWB rows) only, and shared by the tests below.
struct Alignment {
  lias::QuatOrder order = lias::QuatOrder::kWxyzBodyFlipped;
  double offset = 0.0;
  double spread_xyzw = 0.0;
  double spread_wxyz = 0.0;
  double spread_flipped = 0.0;
  double spread_aligned = 0.0;
  std::size_t calibration_rows = 0;
};

const Alignment& Align(const Recording& rec) {
  static const Alignment a = [&] {
    Alignment out;
    out.calibration_rows = rec.uwb.size() / 5;
    const std::size_t to = out.calibration_rows;
    out.spread_xyzw = Spread(rec, lias::Truth(rec.mocap, lias::QuatOrder::kXyzw), 0.0, to);
    out.spread_wxyz = Spread(rec, lias::Truth(rec.mocap, lias::QuatOrder::kWxyz), 0.0, to);
    out.spread_flipped =
        Spread(rec, lias::Truth(rec.mocap, lias::QuatOrder::kWxyzBodyFlipped), 0.0, to);
    const double best = std::min({out.spread_xyzw, out.spread_wxyz, out.spread_flipped});
    out.order = best == out.spread_flipped ? lias::QuatOrder::kWxyzBodyFlipped
                : best == out.spread_xyzw  ? lias::QuatOrder::kXyzw
                                           : lias::QuatOrder::kWxyz;
    const lias::Truth truth(rec.mocap, out.order);
    out.offset = BestOffset(rec, truth, to);
    out.spread_aligned = Spread(rec, truth, out.offset, to);
    return out;
  }();
  return a;
}

#define RTLS_LOAD_LIAS(rec)                               \
  RTLS_REQUIRE_DATA(uwb_path, lias::kDynamicFastUwb);     \
  RTLS_REQUIRE_DATA(mocap_path, lias::kDynamicFastMocap); \
  const Recording& rec = Load(uwb_path, mocap_path);      \
  ASSERT_FALSE(rec.uwb.empty());                          \
  ASSERT_FALSE(rec.mocap.empty())

TEST(LiasReplay, LoaderReadsEveryUwbRowAndDropsTheShiftedOnes) {
  RTLS_LOAD_LIAS(rec);
  // README: 13481 UWB rows, 30 empty cells; about 60 Hz motion capture over the same ~135 s. The 30
  // empty cells are 10 rows missing one anchor's triple at the end, whose values are shifted
  // (lias_data.h): those rows are kept but read as all NaN, every other row is complete.
  EXPECT_EQ(rec.uwb.size(), 13481u);
  int shifted = 0, nan_in_complete = 0;
  for (const auto& row : rec.uwb) {
    shifted += row.shifted ? 1 : 0;
    if (row.shifted) continue;
    for (double d : row.d) nan_in_complete += std::isnan(d) ? 1 : 0;
  }
  EXPECT_EQ(shifted, 10);
  EXPECT_EQ(nan_in_complete, 0);
  EXPECT_GT(rec.mocap.size(), 8000u);
  EXPECT_NEAR(rec.uwb.back().t - rec.uwb.front().t, 135.0, 1.0);
}

TEST(LiasReplay, TheMotionCaptureBodyFrameIsUpsideDownRelativeToTheLeverArms) {
  RTLS_LOAD_LIAS(rec);
  const Alignment& a = Align(rec);
  std::printf(
      "range spread (median |e - anchor median|), tag 0, first 20 %%: quaternion as xyzw "
      "%.4f m, as wxyz %.4f m, as wxyz with the body frame turned 180 deg about x %.4f m\n",
      a.spread_xyzw, a.spread_wxyz, a.spread_flipped);
  // Measured 0.076 / 0.214 / 0.049 m on the whole run (0.048 and 0.041 m for tags 1 and 2 with the
  // flipped frame, 0.085 and 0.131 m as xyzw): the lever arms are 0.16-0.25 m long, so a wrong
  // reading moves the tags by up to 0.3-0.5 m.
  EXPECT_EQ(a.order, lias::QuatOrder::kWxyzBodyFlipped);
  EXPECT_LT(a.spread_flipped, 0.8 * std::min(a.spread_xyzw, a.spread_wxyz));
}

TEST(LiasReplay, ClockOffsetBetweenUwbAndMotionCaptureIsFoundAndSmall) {
  RTLS_LOAD_LIAS(rec);
  const Alignment& a = Align(rec);
  std::printf(
      "clock offset (truth = uwb + offset), first 20 %%: %+.3f s; spread %.4f m at 0, "
      "%.4f m aligned\n",
      a.offset, a.spread_flipped, a.spread_aligned);
  // Both files stamp the same PC clock; aligning must not make things worse, and the offset stays
  // well inside the +-2 s searched (measured +0.10 s for tag 0; tags 1 and 2 give -0.03 s, so part
  // of it may be a lever-arm error along the trolley's x axis, which its forward motion makes look
  // like a time shift).
  EXPECT_LE(a.spread_aligned, a.spread_flipped);
  EXPECT_LT(std::abs(a.offset), 0.5);
}

struct Epoch {
  double t = 0.0;
  Vec3 truth = Vec3::Zero();
  double d[lias::kAnchors];
};

std::vector<Epoch> TagEpochs(const Recording& rec, const Alignment& a, int tag = kTag) {
  const lias::Truth truth(rec.mocap, a.order);
  std::vector<Epoch> out;
  for (const auto& row : rec.uwb) {
    if (row.shifted) continue;  // no usable range (lias_data.h)
    const auto p = truth.TagAt(row.t + a.offset, tag);
    if (!p) continue;
    Epoch e;
    e.t = row.t;
    e.truth = *p;
    for (int j = 0; j < lias::kAnchors; ++j) e.d[j] = row.Range(j, tag);
    out.push_back(e);
  }
  return out;
}

// Horizontal errors of per-epoch 2D fixes, ranges corrected by `cal` (none when null), at the true
// height, or at `height` when it is finite (what a server knows: a fixed tag height).
Errors Replay(const std::vector<Epoch>& epochs, std::size_t from, std::size_t to,
              const AnchorCalibration* cal, const SolverOptions& options,
              double height = std::nan(""), bool three_d = false) {
  std::vector<double> err;
  int failed = 0;
  std::vector<RangeObservation> obs;
  for (std::size_t i = from; i < to; ++i) {
    obs.clear();
    for (int j = 0; j < lias::kAnchors; ++j) {
      if (!std::isfinite(epochs[i].d[j])) continue;
      const double d = cal != nullptr ? cal->Correct(j, epochs[i].d[j]) : epochs[i].d[j];
      const Vec3& a =
          cal != nullptr ? cal->anchors[static_cast<std::size_t>(j)] : lias::Anchors()[j];
      obs.push_back(RangeObservation{a, d, kSigma, false});
    }
    const Solution s =
        three_d ? SolveToa3D(obs.data(), static_cast<int>(obs.size()), options)
                : Solve2D(obs, std::isfinite(height) ? height : epochs[i].truth.z(), options);
    if (!s.ok()) {
      ++failed;
      continue;
    }
    err.push_back((s.pos - epochs[i].truth).head<2>().norm());
  }
  return Summarise(err, failed);
}

// The causal tracker (core/tracker.h, constant velocity, adaptive) fed with the corrected ranges
// one by one (sigma `range_sigma`), started from the first epoch's fix; its position after each
// epoch's updates is scored.
Errors Track(const std::vector<Epoch>& epochs, std::size_t from, std::size_t to,
             const AnchorCalibration& cal, double height, double range_sigma, double accel_sigma,
             int* restarts) {
  TrackerOptions options;
  options.accel_sigma = accel_sigma;
  options.adaptive = true;
  options.height = height;
  Tracker tracker(options);
  std::vector<double> err;
  int failed = 0;
  std::vector<RangeObservation> obs;
  for (std::size_t i = from; i < to; ++i) {
    if (!tracker.valid()) {
      obs.clear();
      for (int j = 0; j < lias::kAnchors; ++j) {
        if (std::isfinite(epochs[i].d[j])) {
          obs.push_back(RangeObservation{cal.anchors[static_cast<std::size_t>(j)],
                                         cal.Correct(j, epochs[i].d[j]), kSigma, false});
        }
      }
      const Solution s = Solve2D(obs, height, SolverOptions());
      if (s.ok()) tracker.UpdateFix(epochs[i].t, s.pos, s.cov);
    } else {
      for (int j = 0; j < lias::kAnchors; ++j) {
        if (!std::isfinite(epochs[i].d[j])) continue;
        tracker.UpdateRange(epochs[i].t, cal.anchors[static_cast<std::size_t>(j)],
                            cal.Correct(j, epochs[i].d[j]), range_sigma);
      }
    }
    if (!tracker.valid()) {
      ++failed;
      continue;
    }
    err.push_back((tracker.position() - epochs[i].truth).head<2>().norm());
  }
  *restarts = tracker.restarts();
  return Summarise(err, failed);
}

AnchorCalibration Calibrate(const std::vector<Epoch>& epochs, std::size_t from, std::size_t to,
                            const CalibrationOptions& options) {
  std::vector<CalibrationEpoch> cal_epochs;
  for (std::size_t i = from; i < to; ++i) {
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
  if (e.n == 0) {
    std::printf("  %-53s n %5d failed %5d  (no fix)\n", what, e.n, e.failed);
    return;
  }
  std::printf(
      "  %-53s n %5d failed %3d  RMSE %.3f m  CEP50 %.3f m  CEP95 %.3f m  max %.2f m  "
      "> 0.5 m %d\n",
      what, e.n, e.failed, e.rmse, e.median, e.cep95, e.max, e.beyond_half_metre);
}

TEST(LiasReplay, AnchorBiasesLearntOnTheFirstFifthCutTheErrorOnTheRest) {
  RTLS_LOAD_LIAS(rec);
  const Alignment& a = Align(rec);
  const std::vector<Epoch> epochs = TagEpochs(rec, a);
  ASSERT_GT(epochs.size(), 13000u);
  const std::size_t split = epochs.size() / 5;
  const std::size_t n = epochs.size();
  const SolverOptions plain;

  // The tag height a server would configure: the median truth height of the calibration part.
  std::vector<double> z;
  for (std::size_t i = 0; i < split; ++i) z.push_back(epochs[i].truth.z());
  const double height = Median(z);

  const Errors naive_all = Replay(epochs, 0, n, nullptr, plain);
  const Errors naive = Replay(epochs, split, n, nullptr, plain);

  CalibrationOptions bias_only;
  bias_only.range_sigma = kSigma;
  const AnchorCalibration cal = Calibrate(epochs, 0, split, bias_only);
  ASSERT_TRUE(cal.ok()) << SolveStatusName(cal.status);
  const Errors corrected = Replay(epochs, split, n, &cal, plain);
  const Errors corrected_fixed_height = Replay(epochs, split, n, &cal, plain, height);
  // All anchors are within 4 mm of one plane: a 3D solve has no vertical geometry.
  const Errors corrected_3d = Replay(epochs, split, n, &cal, plain, height, true);

  // The same with the truth not shifted in time (offset 0), calibration included.
  Alignment unshifted = a;
  unshifted.offset = 0.0;
  const std::vector<Epoch> epochs0 = TagEpochs(rec, unshifted);
  const AnchorCalibration cal0 = Calibrate(epochs0, 0, epochs0.size() / 5, bias_only);
  ASSERT_TRUE(cal0.ok());
  const Errors corrected_unshifted =
      Replay(epochs0, epochs0.size() / 5, epochs0.size(), &cal0, plain);

  CalibrationOptions with_scale = bias_only;
  with_scale.estimate_scale = true;
  const AnchorCalibration cal_scale = Calibrate(epochs, 0, split, with_scale);
  ASSERT_TRUE(cal_scale.ok());
  const Errors corrected_scale = Replay(epochs, split, n, &cal_scale, plain);

  CalibrationOptions with_positions = bias_only;
  with_positions.estimate_positions = true;
  const AnchorCalibration cal_pos = Calibrate(epochs, 0, split, with_positions);
  ASSERT_TRUE(cal_pos.ok());
  const Errors corrected_pos = Replay(epochs, split, n, &cal_pos, plain);

  SolverOptions cauchy;
  cauchy.loss = RobustLoss::kCauchy;
  cauchy.loss_scale = 1.5;
  const Errors corrected_cauchy = Replay(epochs, split, n, &cal, cauchy);
  SolverOptions rejection;
  rejection.rejection = OutlierRejection::kAuto;
  const Errors corrected_rejection = Replay(epochs, split, n, &cal, rejection);

  // The tracker's two settings from the first 20 % too: the range sigma is the calibration's
  // residual RMS, the acceleration sigma the best of a few on the first 20 % (truth known there).
  int restarts = 0;
  const double range_sigma = cal.rms_after;
  double accel_sigma = 1.0, best_calibration_rmse = 1e9;
  for (const double q : {0.25, 0.5, 1.0, 2.0, 4.0}) {
    const Errors e = Track(epochs, 0, split, cal, height, range_sigma, q, &restarts);
    if (e.rmse < best_calibration_rmse) best_calibration_rmse = e.rmse, accel_sigma = q;
  }
  const Errors tracked = Track(epochs, split, n, cal, height, range_sigma, accel_sigma, &restarts);
  const Errors tracked_default = Track(epochs, split, n, cal, height, kSigma, 1.0, &restarts);

  // Not a result: biases fitted on the evaluation part itself, the most a constant bias can give.
  const AnchorCalibration oracle = Calibrate(epochs, split, n, bias_only);
  ASSERT_TRUE(oracle.ok());
  const Errors corrected_oracle = Replay(epochs, split, n, &oracle, plain);

  std::printf(
      "LIAS dynamic_fast, tag 0, 2D (Eigen fast path), offset %+.3f s, %zu epochs, "
      "calibration on the first %zu, tag height %.3f m:\n",
      a.offset, n, split, height);
  Print("naive, whole run", naive_all);
  Print("naive, last 80 %", naive);
  Print("per-anchor bias (Huber), last 80 %", corrected);
  Print("  same, at the fixed tag height", corrected_fixed_height);
  Print("  same, truth not shifted in time (offset 0)", corrected_unshifted);
  Print("  same, 3D solve", corrected_3d);
  Print("per-anchor bias + scale, last 80 %", corrected_scale);
  Print("per-anchor bias + anchor positions, last 80 %", corrected_pos);
  Print("per-anchor bias, Cauchy 1.5 sigma solve, last 80 %", corrected_cauchy);
  Print("per-anchor bias, outlier rejection (kAuto), last 80 %", corrected_rejection);
  Print("per-anchor bias, causal tracker on ranges, last 80 %", tracked);
  Print("  same, sigma 0.1 m, accel 1 m/s^2 (not tuned)", tracked_default);
  Print("(oracle: biases fitted on the last 80 % itself)", corrected_oracle);
  std::printf("  biases (m):");
  for (int j = 0; j < lias::kAnchors; ++j)
    std::printf(" %.3f+-%.3f", cal.bias[j], cal.bias_sigma[j]);
  std::printf(
      "\n  range residual RMS on the first 20 %%: %.3f m before, %.3f m after bias, %.3f m "
      "after bias + scale, %.3f m after bias + positions; tracker: range sigma %.3f m, accel sigma "
      "%.2f m/s^2, restarts %d\n",
      cal.rms_before, cal.rms_after, cal_scale.rms_after, cal_pos.rms_after, range_sigma,
      accel_sigma, restarts);

  // Measured (truth with the body frame flipped, offset +0.053 s from the first 20 %, the 10
  // shifted rows dropped): naive 0.180 m on the last 80 %; per-anchor biases from the first 20 %
  // 0.068 m per epoch (0.078 m with the truth not shifted in time), the causal tracker on the
  // corrected ranges 0.064 m; the oracle 0.063 m, so a constant bias per anchor is close to all
  // there is. Scale fitted on 20 % does not generalise (the first fifth has no range below 1.2 m),
  // anchor positions change nothing. What is left is mostly a bias that depends on the anchor's
  // azimuth in the trolley's frame (antenna pattern, +-5 cm), which needs the tag's orientation.
  // Target 0.12 m; tolerances 0.08 m per epoch (also at the fixed height) and 0.075 m for the
  // tracker.
  EXPECT_NEAR(naive_all.rmse, 0.18, 0.03);
  EXPECT_LT(corrected.rmse, 0.08);
  EXPECT_LT(corrected.rmse, 0.5 * naive.rmse);
  EXPECT_LT(corrected.cep95, 0.5 * naive.cep95);
  EXPECT_LT(corrected_fixed_height.rmse, 0.08);
  EXPECT_EQ(tracked.failed, 0);
  EXPECT_LT(tracked.rmse, 0.075);
  for (int j = 0; j < lias::kAnchors; ++j) {
    EXPECT_GT(cal.bias[j], 0.05) << "anchor " << j;
    EXPECT_LT(cal.bias[j], 0.40) << "anchor " << j;
  }
}

// The same pipeline, nothing changed, on the trolley's other two tags: the quaternion reading from
// tag 0, each tag's clock offset and biases from its own first 20 %.
TEST(LiasReplay, TheSamePipelineHoldsForTheOtherTwoTags) {
  RTLS_LOAD_LIAS(rec);
  const Alignment& a0 = Align(rec);
  const lias::Truth truth(rec.mocap, a0.order);
  const SolverOptions plain;
  for (int tag = 1; tag < lias::kTags; ++tag) {
    Alignment a = a0;
    a.offset = BestOffset(rec, truth, a.calibration_rows, tag);
    const std::vector<Epoch> epochs = TagEpochs(rec, a, tag);
    ASSERT_GT(epochs.size(), 13000u);
    const std::size_t split = epochs.size() / 5;
    CalibrationOptions bias_only;
    bias_only.range_sigma = kSigma;
    const AnchorCalibration cal = Calibrate(epochs, 0, split, bias_only);
    ASSERT_TRUE(cal.ok());
    const Errors naive = Replay(epochs, split, epochs.size(), nullptr, plain);
    const Errors corrected = Replay(epochs, split, epochs.size(), &cal, plain);
    std::printf("tag %d, offset %+.3f s:\n", tag, a.offset);
    Print("naive, last 80 %", naive);
    Print("per-anchor bias, last 80 %", corrected);
    // Measured: tag 1 0.153 -> 0.060 m (offset -0.027 s), tag 2 0.147 -> 0.056 m (-0.057 s).
    EXPECT_LT(corrected.rmse, 0.08) << "tag " << tag;
    EXPECT_LT(corrected.rmse, 0.5 * naive.rmse) << "tag " << tag;
  }
}

// Online calibration the way a site runs it (core/online_calibration.h through the Engine): the
// static recording's three tags stand at the surveyed pose of the recording's static-pose table and
// are the site's reference tags; the engine learns each anchor's bias from their 15 s of ranges,
// then solves the dynamic run's tag 0 epoch by epoch (no tracker), with calibration.apply or
// without. The dynamic run's truth is used only to score: nothing is learnt from it. Beside the
// naive per-epoch Gauss-Newton 2D solve at the true height.
TEST(LiasReplay, OnlineCalibrationFromStaticReferenceTagsCutsTheDynamicErrorByMoreThanHalf) {
  RTLS_LOAD_LIAS(rec);
  RTLS_REQUIRE_DATA(static_path, lias::kStaticPose1Uwb);
  const std::vector<lias::UwbRow> still = lias::LoadUwb(static_path);
  ASSERT_GT(still.size(), 1000u);
  const Alignment& a = Align(rec);
  const std::vector<Epoch> epochs = TagEpochs(rec, a);
  ASSERT_GT(epochs.size(), 13000u);

  // The trolley's centroid height from the motion capture; the tags at the static pose are the
  // centroid plus the yawed lever arms (lias::Truth: world = centroid + Rz(yaw) * arm).
  std::vector<double> zc, zt;
  for (const auto& m : rec.mocap) zc.push_back(m.centroid.z());
  for (const Epoch& e : epochs) zt.push_back(e.truth.z());
  const double yaw = lias::kStaticPose1YawDeg * M_PI / 180.0;
  const Eigen::Matrix3d rz = Eigen::AngleAxisd(yaw, Vec3::UnitZ()).toRotationMatrix();
  const Vec3 centroid(lias::kStaticPose1X, lias::kStaticPose1Y, Median(zc));

  Site site;
  site.name = "lias";
  site.bounds_min = Vec2(-5, -4);
  site.bounds_max = Vec2(5, 4);
  site.tag_height = Median(zt);
  site.radio.range_sigma = kSigma;
  for (int j = 0; j < lias::kAnchors; ++j) {
    site.anchors.push_back({"A" + std::to_string(j), lias::Anchors()[j], 0.0});
  }
  for (int k = 0; k < lias::kTags; ++k) {
    const Vec3 p = centroid + rz * lias::TagLeverArms()[static_cast<std::size_t>(k)];
    site.tags.push_back({"ref-" + std::to_string(k), TagKind::kReference, p.z(), p});
  }
  site.tags.push_back({"tag-0", TagKind::kUnknown, site.tag_height, std::nullopt});
  ASSERT_TRUE(ValidateSite(site).ok());

  const auto epoch_of = [](const std::string& tag, double t, const auto& range_of) {
    RangeEpoch e;
    e.tag = tag;
    e.t = t;
    for (int j = 0; j < lias::kAnchors; ++j) {
      const double d = range_of(j);
      if (std::isfinite(d)) e.ranges.push_back({"A" + std::to_string(j), d});
    }
    return e;
  };
  // `rejection`: the engine's outlier rejection; `sigma`: the site's range sigma; `rejected`: the
  // share of tag 0's fixes that dropped an anchor.
  const auto run = [&](bool apply, std::vector<AnchorBiasEstimate>* learnt,
                       OutlierRejection rejection = DefaultEngineSolverOptions().rejection,
                       double sigma = kSigma, double* rejected = nullptr) {
    EngineOptions options;
    options.tracking = false;
    options.calibration.apply = apply;
    options.solver.rejection = rejection;
    Site with_sigma = site;
    with_sigma.radio.range_sigma = sigma;
    Engine engine(with_sigma, options);
    EngineOutput out;
    for (const lias::UwbRow& row : still) {
      if (row.shifted) continue;
      for (int k = 0; k < lias::kTags; ++k) {
        const RangeEpoch e =
            epoch_of("ref-" + std::to_string(k), row.t, [&](int j) { return row.Range(j, k); });
        EXPECT_TRUE(engine.Push(e, row.t, &out).ok());
      }
    }
    *learnt = engine.Calibration();
    std::vector<double> err;
    int failed = 0, dropped = 0;
    for (const Epoch& ep : epochs) {
      out = {};
      const RangeEpoch e = epoch_of("tag-0", ep.t, [&](int j) { return ep.d[j]; });
      EXPECT_TRUE(engine.Push(e, ep.t, &out).ok());
      if (out.fixes.empty()) {
        ++failed;
        continue;
      }
      if (!out.fixes.back().rejected.empty()) ++dropped;
      err.push_back((out.fixes.back().pos - ep.truth).head<2>().norm());
    }
    if (rejected != nullptr) *rejected = err.empty() ? 0.0 : dropped / double(err.size());
    return Summarise(err, failed);
  };
  std::vector<AnchorBiasEstimate> learnt, unused;
  const Errors naive = Replay(epochs, 0, epochs.size(), nullptr, SolverOptions());
  double rejected_off = 0.0, rejected_on = 0.0, rejected_wide = 0.0;
  const Errors engine_off =
      run(false, &unused, DefaultEngineSolverOptions().rejection, kSigma, &rejected_off);
  const Errors engine_on =
      run(true, &learnt, DefaultEngineSolverOptions().rejection, kSigma, &rejected_on);
  // Why the Engine without calibration is worse than the naive solve: its outlier rejection. The
  // anchors' biases (0.11-0.24 m, all long) make every epoch's all-anchor fit fail its chi-square
  // at the site's sigma (0.1 m), so the rejection drops the anchors that disagree most, and with
  // them the geometry that averaged the biases out. Without rejection the Engine is the naive
  // solve at the fixed tag height; at sigma 0.2 m (what rtls-eval's LIAS site says) the test
  // rarely fires.
  const Errors engine_plain = run(false, &unused, OutlierRejection::kNone);
  const Errors engine_wide =
      run(false, &unused, DefaultEngineSolverOptions().rejection, 0.2, &rejected_wide);
  const Errors naive_fixed =
      Replay(epochs, 0, epochs.size(), nullptr, SolverOptions(), site.tag_height);
  std::printf("online calibration from the static pose's 3 reference tags (%zu rows), tag 0:\n",
              still.size());
  Print("naive per-epoch 2D Gauss-Newton, whole run", naive);
  Print("naive, at the fixed tag height", naive_fixed);
  Print("Engine per epoch, calibration off", engine_off);
  std::printf("    (an anchor rejected in %.1f %% of its fixes)\n", 100.0 * rejected_off);
  Print("Engine per epoch, calibration off, no outlier rejection", engine_plain);
  Print("Engine per epoch, calibration off, site range_sigma 0.2 m", engine_wide);
  std::printf("    (an anchor rejected in %.1f %% of its fixes)\n", 100.0 * rejected_wide);
  Print("Engine per epoch, calibration.apply", engine_on);
  std::printf("    (an anchor rejected in %.1f %% of its fixes)\n", 100.0 * rejected_on);
  // For comparison: the batch calibration from the dynamic run's own first 20 % (truth known).
  CalibrationOptions bias_only;
  bias_only.range_sigma = kSigma;
  const AnchorCalibration batch = Calibrate(epochs, 0, epochs.size() / 5, bias_only);
  std::printf("  learnt online (m):");
  for (const AnchorBiasEstimate& b : learnt) std::printf(" %.3f+-%.3f", b.bias, b.sigma);
  std::printf("\n  batch, dynamic first 20 %%:");
  for (int j = 0; j < lias::kAnchors; ++j) std::printf(" %.3f", batch.bias[j]);
  std::printf("\n");
  for (const AnchorBiasEstimate& b : learnt) {
    EXPECT_TRUE(b.applied);
    EXPECT_GE(b.samples, 1000);  // 3 tags x ~1500 rows, a few gated
  }
  EXPECT_EQ(engine_on.failed, 0);
  EXPECT_LT(engine_on.rmse, 0.5 * naive.rmse);
  EXPECT_LT(engine_on.rmse, 0.5 * engine_off.rmse);
  // The explanation holds: the rejection fires on most epochs at sigma 0.1 m and costs the error;
  // without it, or at an honest sigma, the Engine is the naive solve (the fixed height costs
  // nothing here: the trolley's height hardly changes); calibrated ranges no longer trip it.
  EXPECT_GT(rejected_off, 0.5);
  EXPECT_GT(engine_off.rmse, engine_plain.rmse + 0.05);
  EXPECT_NEAR(engine_plain.rmse, naive_fixed.rmse, 0.005);
  EXPECT_NEAR(engine_wide.rmse, naive.rmse, 0.01);
  EXPECT_LT(rejected_wide, 0.05);
  EXPECT_LT(rejected_on, 0.05);
}

}  // namespace
}  // namespace rtls::core
