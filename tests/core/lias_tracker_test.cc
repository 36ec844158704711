// Replay of the LIAS-CUHKSZ planar TWR recording (dynamic "fast" run, tag 0, 100 Hz, 8 anchors)
// through the tracker: per-epoch 2D fixes (the Eigen TOA solver) against the tracker fed with those
// fixes, and the tracker fed with the raw ranges directly. Both without bias correction, and both
// with the same simple correction (the README's median range bias, 0.21 m, subtracted from every
// range). Truth: motion capture, quaternion read as (qw, qx, qy, qz) with the body frame turned
// 180 deg about x (see lias_data.h), tag 0's lever arm; the clock offset between the two files is
// found here on the per-epoch fixes and shared by all pipelines.
// Loader: tools/eval/lias_data.h (the evaluation tool's).
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <vector>

#include "core/smoother.h"
#include "core/toa_solver.h"
#include "core/tracker.h"
#include "test_util.h"
#include "tools/eval/lias_data.h"

namespace rtls::core {
namespace {

namespace lias = ::rtls::eval::lias;

constexpr int kTag = 0;
constexpr double kRangeSigma = 0.1;  // m: the recording's range scatter (MAD 0.086 m)
// m: what the range-update tracker assumes for one range: the scatter plus the spread of the
// anchors' biases (0.12-0.30 m). At 0.1 m the uncorrected ranges' biases gate 17 % of the ranges
// and the RMSE rises to 0.30 m; at 0.2 m 0.1 % are gated.
constexpr double kTrackerRangeSigma = 0.2;
constexpr double kSimpleBias = 0.21;  // m: the README's median range error of tag 0

struct Epoch {
  double t = 0.0;
  double d[lias::kAnchors];
};

struct Data {
  std::vector<Epoch> epochs;
  std::vector<lias::MocapRow> mocap;
};

const Data* LoadData(const std::string& uwb_path, const std::string& mocap_path) {
  static Data data;
  static bool loaded = false;
  if (!loaded) {
    loaded = true;
    for (const auto& row : lias::LoadUwb(uwb_path)) {
      Epoch e;
      e.t = row.t;
      for (int j = 0; j < lias::kAnchors; ++j) e.d[j] = row.Range(j, kTag);
      data.epochs.push_back(e);
    }
    data.mocap = lias::LoadMocap(mocap_path);
  }
  return &data;
}

// Per-epoch fixes at a fixed height; ok == false where the solver failed.
struct EpochFix {
  bool ok = false;
  Vec3 pos = Vec3::Zero();
  Mat3 cov = Mat3::Zero();
};

std::vector<EpochFix> SolveEpochs(const std::vector<Epoch>& epochs, double height, double bias) {
  std::vector<EpochFix> fixes(epochs.size());
  RangeObservation obs[lias::kAnchors];
  const SolverOptions options;
  for (size_t i = 0; i < epochs.size(); ++i) {
    int n = 0;
    for (int j = 0; j < lias::kAnchors; ++j) {
      if (!std::isfinite(epochs[i].d[j])) continue;
      obs[n++] = RangeObservation{lias::Anchors()[static_cast<size_t>(j)], epochs[i].d[j] - bias,
                                  kRangeSigma, false};
    }
    const Solution s = SolveToa2D(obs, n, height, options);
    if (!s.ok()) continue;
    fixes[i].ok = true;
    fixes[i].pos = s.pos;
    fixes[i].cov = s.cov;
  }
  return fixes;
}

TrackerOptions LiasTrackerOptions(double height) {
  TrackerOptions o;
  o.accel_sigma = 1.0;  // a trolley pushed by hand, 0.49 m/s mean speed with stops and turns
  o.adaptive = true;
  o.height = height;
  return o;
}

// Tracker positions after each epoch's update from the per-epoch fixes (invalid where no track).
std::vector<EpochFix> TrackFixes(const std::vector<Epoch>& epochs,
                                 const std::vector<EpochFix>& fixes, const TrackerOptions& options,
                                 int* restarts) {
  Tracker tracker(options);
  std::vector<EpochFix> out(epochs.size());
  for (size_t i = 0; i < epochs.size(); ++i) {
    if (fixes[i].ok) tracker.UpdateFix(epochs[i].t, fixes[i].pos, fixes[i].cov);
    if (!tracker.valid()) continue;
    out[i].ok = true;
    out[i].pos = tracker.position();
  }
  *restarts = tracker.restarts();
  return out;
}

// Tracker positions from the raw ranges (the first per-epoch fix starts the track).
std::vector<EpochFix> TrackRanges(const std::vector<Epoch>& epochs,
                                  const std::vector<EpochFix>& fixes, double bias,
                                  const TrackerOptions& options, int* restarts,
                                  double* gated_share) {
  Tracker tracker(options);
  std::vector<EpochFix> out(epochs.size());
  int gated = 0, total = 0;
  for (size_t i = 0; i < epochs.size(); ++i) {
    if (!tracker.valid()) {
      if (fixes[i].ok) tracker.UpdateFix(epochs[i].t, fixes[i].pos, fixes[i].cov);
    } else {
      for (int j = 0; j < lias::kAnchors; ++j) {
        if (!std::isfinite(epochs[i].d[j])) continue;
        const TrackUpdate u =
            tracker.UpdateRange(epochs[i].t, lias::Anchors()[static_cast<size_t>(j)],
                                epochs[i].d[j] - bias, kTrackerRangeSigma);
        ++total;
        if (u == TrackUpdate::kGated) ++gated;
      }
    }
    if (!tracker.valid()) continue;
    out[i].ok = true;
    out[i].pos = tracker.position();
  }
  *restarts = tracker.restarts();
  *gated_share = total > 0 ? static_cast<double>(gated) / total : 0.0;
  return out;
}

// Horizontal RMSE over the epochs where `mask` (the per-epoch solver) and `est` both have a value
// and the truth exists, truth at t + offset.
double Rmse(const std::vector<Epoch>& epochs, const std::vector<EpochFix>& est,
            const std::vector<EpochFix>& mask, const lias::Truth& truth, double offset, int* n) {
  double sum = 0.0;
  *n = 0;
  for (size_t i = 0; i < epochs.size(); ++i) {
    if (!est[i].ok || !mask[i].ok) continue;
    const auto p = truth.TagAt(epochs[i].t + offset, kTag);
    if (!p) continue;
    sum += (est[i].pos - *p).head<2>().squaredNorm();
    ++*n;
  }
  return *n > 0 ? std::sqrt(sum / *n) : std::nan("");
}

// The clock offset (truth time = UWB time + offset) minimising the per-epoch fixes' RMSE: 20 ms
// grid over +-1 s, then 2 ms around the best.
double BestOffset(const std::vector<Epoch>& epochs, const std::vector<EpochFix>& fixes,
                  const lias::Truth& truth) {
  double best = 0.0, best_rmse = 1e9;
  int n = 0;
  for (int k = -50; k <= 50; ++k) {
    const double r = Rmse(epochs, fixes, fixes, truth, 0.02 * k, &n);
    if (r < best_rmse) best_rmse = r, best = 0.02 * k;
  }
  const double coarse = best;
  for (int k = -10; k <= 10; ++k) {
    const double r = Rmse(epochs, fixes, fixes, truth, coarse + 0.002 * k, &n);
    if (r < best_rmse) best_rmse = r, best = coarse + 0.002 * k;
  }
  return best;
}

double MedianHeight(const std::vector<lias::MocapRow>& mocap, const lias::Truth& truth) {
  std::vector<double> z;
  for (size_t i = 0; i < mocap.size(); i += 10) {
    const auto p = truth.TagAt(mocap[i].t, kTag);
    if (p) z.push_back(p->z());
  }
  std::nth_element(z.begin(), z.begin() + static_cast<std::ptrdiff_t>(z.size() / 2), z.end());
  return z[z.size() / 2];
}

TEST(LiasTracker, TheTrackerBeatsThePerEpochSolverOnTheDynamicFastRun) {
  RTLS_REQUIRE_DATA(uwb_path, lias::kDynamicFastUwb);
  RTLS_REQUIRE_DATA(mocap_path, lias::kDynamicFastMocap);
  const Data* data = LoadData(uwb_path, mocap_path);
  ASSERT_GT(data->epochs.size(), 13000u);
  const lias::Truth truth(data->mocap, lias::QuatOrder::kWxyzBodyFlipped);
  ASSERT_FALSE(truth.empty());
  // Tag 0 is solved in 2D at its (nearly constant) height, for every pipeline alike.
  const double height = MedianHeight(data->mocap, truth);
  const TrackerOptions options = LiasTrackerOptions(height);

  double offset = 0.0;
  for (const double bias : {0.0, kSimpleBias}) {
    const std::vector<EpochFix> fixes = SolveEpochs(data->epochs, height, bias);
    if (bias == 0.0) offset = BestOffset(data->epochs, fixes, truth);
    int restarts_fix = 0, restarts_range = 0, n_epoch = 0, n_fix = 0, n_range = 0;
    double gated_share = 0.0;
    const std::vector<EpochFix> tracked = TrackFixes(data->epochs, fixes, options, &restarts_fix);
    const std::vector<EpochFix> ranged =
        TrackRanges(data->epochs, fixes, bias, options, &restarts_range, &gated_share);
    // The history export's smoothed track over the same fixes.
    std::vector<TrackPoint> points;
    std::vector<size_t> index;
    for (size_t i = 0; i < fixes.size(); ++i) {
      if (!fixes[i].ok) continue;
      points.push_back(TrackPoint{data->epochs[i].t, fixes[i].pos, fixes[i].cov});
      index.push_back(i);
    }
    SmootherOptions smoother_options;
    smoother_options.tracker = options;
    const std::vector<SmoothedPoint> smoothed_points = SmoothTrack(points, smoother_options);
    std::vector<EpochFix> smoothed(data->epochs.size());
    for (size_t k = 0; k < index.size(); ++k) {
      smoothed[index[k]].ok = smoothed_points[k].valid;
      smoothed[index[k]].pos = smoothed_points[k].pos;
    }
    int n_smooth = 0;
    const double rmse_smooth = Rmse(data->epochs, smoothed, fixes, truth, offset, &n_smooth);
    const double rmse_epoch = Rmse(data->epochs, fixes, fixes, truth, offset, &n_epoch);
    const double rmse_fix = Rmse(data->epochs, tracked, fixes, truth, offset, &n_fix);
    const double rmse_range = Rmse(data->epochs, ranged, fixes, truth, offset, &n_range);
    std::printf(
        "LIAS dynamic_fast tag 0, height %.3f m, clock offset %+.3f s, range bias removed %.2f m:\n"
        "  per-epoch solver   RMSE %.3f m (n %d)\n"
        "  tracker on fixes   RMSE %.3f m (n %d, restarts %d)\n"
        "  tracker on ranges  RMSE %.3f m (n %d, restarts %d, %.1f %% of ranges gated)\n"
        "  smoothed (RTS)     RMSE %.3f m (n %d)\n",
        height, offset, bias, rmse_epoch, n_epoch, rmse_fix, n_fix, restarts_fix, rmse_range,
        n_range, restarts_range, 100.0 * gated_share, rmse_smooth, n_smooth);
    // Measured (this data, these settings): without correction 0.172 m per epoch, 0.171 m tracker
    // on fixes and on ranges, 0.169 m smoothed; with 0.21 m removed 0.091, 0.089, 0.089, 0.087 m.
    // (With the quaternion read as (qx, qy, qz, qw) and the 10 shifted rows read in place, as
    // before, these were 0.206 / 0.153 m per epoch.) Per-anchor biases learnt on the first 20 %
    // take the tracker to 0.064 m on the rest (lias_replay_test).
    EXPECT_GT(n_fix, 13000);
    EXPECT_GT(n_range, 13000);
    EXPECT_LT(rmse_fix, rmse_epoch);
    EXPECT_LT(rmse_range, rmse_epoch);
    EXPECT_LT(rmse_smooth, rmse_epoch);
    EXPECT_EQ(restarts_fix, 0);
  }
}

}  // namespace
}  // namespace rtls::core
