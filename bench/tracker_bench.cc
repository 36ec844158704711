// Tracker throughput: updates per second for a fix update, a range update, the lane constraint and
// the batch smoother. Inputs are precomputed (seeded) so that only the update is timed.
#include <benchmark/benchmark.h>

#include <cstdint>
#include <random>
#include <string>
#include <vector>

#include "core/lane_constraint.h"
#include "core/smoother.h"
#include "core/tracker.h"

namespace rtls::core {
namespace {

constexpr int kInputs = 4096;  // a ring of inputs replayed in order, time always advancing

struct FixInput {
  Vec3 pos;
};

std::vector<FixInput> MakeFixes() {
  std::mt19937_64 rng(1);
  std::normal_distribution<double> gauss(0.0, 0.1);
  std::vector<FixInput> v(kInputs);
  for (int k = 0; k < kInputs; ++k) v[k].pos = Vec3(10.0 + gauss(rng), 5.0 + gauss(rng), 1.0);
  return v;
}

void BM_TrackerFixUpdate(benchmark::State& state) {
  const std::vector<FixInput> fixes = MakeFixes();
  const Mat3 cov = Mat3::Identity() * 0.01;
  Tracker tracker;
  double t = 0.0;
  size_t i = 0;
  for (auto _ : state) {
    t += 0.01;
    benchmark::DoNotOptimize(tracker.UpdateFix(t, fixes[i].pos, cov));
    i = (i + 1) % fixes.size();
  }
  state.SetItemsProcessed(state.iterations());
}
BENCHMARK(BM_TrackerFixUpdate);

void BM_Tracker3DFixUpdate(benchmark::State& state) {
  const std::vector<FixInput> fixes = MakeFixes();
  const Mat3 cov = Mat3::Identity() * 0.01;
  Tracker3D tracker;
  double t = 0.0;
  size_t i = 0;
  for (auto _ : state) {
    t += 0.01;
    benchmark::DoNotOptimize(tracker.UpdateFix(t, fixes[i].pos, cov));
    i = (i + 1) % fixes.size();
  }
  state.SetItemsProcessed(state.iterations());
}
BENCHMARK(BM_Tracker3DFixUpdate);

// One range at a time (round-robin TWR) over `anchors`, every `dt` s, into a track started at the
// tag; the ranges (seeded noise of `sigma`) are precomputed so that only UpdateRange is timed.
template <typename TrackerT>
void RangeUpdates(benchmark::State& state, const std::vector<Vec3>& anchors, const Vec3& tag,
                  std::uint64_t seed, double sigma, double dt) {
  std::mt19937_64 rng(seed);
  std::normal_distribution<double> gauss(0.0, sigma);
  std::vector<double> ranges(kInputs);
  for (int k = 0; k < kInputs; ++k)
    ranges[k] = (tag - anchors[k % anchors.size()]).norm() + gauss(rng);
  TrackerT tracker;
  tracker.UpdateFix(0.0, tag, Mat3::Identity() * 0.01);
  double t = 0.0;
  size_t i = 0;
  for (auto _ : state) {
    t += dt;
    benchmark::DoNotOptimize(tracker.UpdateRange(t, anchors[i % anchors.size()], ranges[i], sigma));
    i = (i + 1) % ranges.size();
  }
  state.SetItemsProcessed(state.iterations());
}

void BM_TrackerRangeUpdate(benchmark::State& state) {
  RangeUpdates<Tracker>(state, {Vec3(0, 0, 3), Vec3(20, 0, 3), Vec3(20, 12, 3), Vec3(0, 12, 3)},
                        Vec3(10.0, 5.0, 1.0), 2, 0.05, 0.0025);
}
BENCHMARK(BM_TrackerRangeUpdate);

// The 3D track, anchors on two levels.
void BM_Tracker3DRangeUpdate(benchmark::State& state) {
  RangeUpdates<Tracker3D>(state,
                          {Vec3(0, 0, 0.3), Vec3(8, 0, 0.3), Vec3(8, 6, 0.3), Vec3(0, 6, 0.3),
                           Vec3(0, 0, 2.4), Vec3(8, 0, 2.4), Vec3(8, 6, 2.4), Vec3(0, 6, 2.4)},
                          Vec3(4.0, 3.0, 1.4), 4, 0.08, 1.0 / 170.0);
}
BENCHMARK(BM_Tracker3DRangeUpdate);

// A fix update followed by the lane constraint on a 20-aisle site (the nearest-lane search is
// linear in the aisles).
void BM_TrackerFixUpdateWithLane(benchmark::State& state) {
  Site site;
  for (int a = 0; a < 20; ++a) {
    Aisle aisle;
    aisle.id = "A" + std::to_string(a);
    aisle.polyline = {Vec2(0, 3.0 * a), Vec2(60, 3.0 * a)};
    aisle.width = 2.8;
    site.aisles.push_back(aisle);
  }
  std::mt19937_64 rng(3);
  std::normal_distribution<double> gauss(0.0, 0.1);
  std::vector<Vec3> fixes(kInputs);
  for (int k = 0; k < kInputs; ++k) fixes[k] = Vec3(5.0 + 0.01 * k, 30.0 + gauss(rng), 1.0);
  const Mat3 cov = Mat3::Identity() * 0.01;
  Tracker tracker;
  LaneConstraint lane(&site);
  double t = 0.0;
  size_t i = 0;
  for (auto _ : state) {
    t += 0.01;
    if (i == 0) tracker.Reset();  // restart the drive at the start of the ring
    tracker.UpdateFix(t, fixes[i], cov);
    benchmark::DoNotOptimize(lane.Apply(t, &tracker));
    i = (i + 1) % fixes.size();
  }
  state.SetItemsProcessed(state.iterations());
}
BENCHMARK(BM_TrackerFixUpdateWithLane);

void BM_SmoothTrack(benchmark::State& state) {
  const std::vector<FixInput> fixes = MakeFixes();
  std::vector<TrackPoint> points(fixes.size());
  for (size_t k = 0; k < fixes.size(); ++k) {
    points[k].t = 0.1 * static_cast<double>(k);
    points[k].pos = fixes[k].pos;
    points[k].cov = Mat3::Identity() * 0.01;
  }
  for (auto _ : state) benchmark::DoNotOptimize(SmoothTrack(points));
  state.SetItemsProcessed(state.iterations() * static_cast<int64_t>(points.size()));
}
BENCHMARK(BM_SmoothTrack);

}  // namespace
}  // namespace rtls::core

BENCHMARK_MAIN();
