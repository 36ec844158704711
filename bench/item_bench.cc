// Items (issue 14): the cost of one item report, at rest and while moving, against a moving tag's.
//   BM_ItemEstimator{AtRest,Moving}: ItemEstimator::Push alone, inputs (ranges and the epoch's fix)
//     precomputed, so only the item update is timed.
//   BM_Engine{Item,Person}Report/{at_rest}: one `ranges` report through core::Engine::Push (solve,
//     tracker or item estimator, zones), 1000 tags of the kind round robin, 8 anchors a report.
// Seeded; nothing asserts a time.
#include <benchmark/benchmark.h>

#include <cmath>
#include <random>
#include <string>
#include <vector>

#include "core/engine.h"
#include "core/item_estimator.h"
#include "core/toa_solver.h"

namespace rtls::core {
namespace {

constexpr double kSigma = 0.05;
constexpr int kInputs = 4096;

std::vector<Vec3> Anchors() {
  return {{0, 0, 6},  {20, 0, 6},  {20, 14, 6}, {0, 14, 6},
          {10, 0, 6}, {10, 14, 6}, {0, 7, 6},   {20, 7, 6}};
}

struct Input {
  std::vector<RangeObservation> obs;
  std::vector<int> ids;
  Solution fix;
};

// kInputs epochs at 10 Hz: standing at (8, 6) or walking a 1.5 m circle at 0.45 m/s.
std::vector<Input> MakeInputs(bool moving) {
  std::mt19937_64 rng(1);
  std::normal_distribution<double> noise(0.0, kSigma);
  const std::vector<Vec3> anchors = Anchors();
  std::vector<Input> v(kInputs);
  for (int k = 0; k < kInputs; ++k) {
    const double a = 0.3 * 0.1 * k;
    const Vec3 p =
        moving ? Vec3(8 + 1.5 * std::cos(a), 6 + 1.5 * std::sin(a), 1.0) : Vec3(8, 6, 1.0);
    for (size_t i = 0; i < anchors.size(); ++i) {
      RangeObservation o;
      o.anchor = anchors[i];
      o.range = (p - anchors[i]).norm() + noise(rng);
      o.sigma = kSigma;
      v[k].obs.push_back(o);
      v[k].ids.push_back(static_cast<int>(i));
    }
    SolverOptions so;
    so.rejection = OutlierRejection::kAuto;
    v[k].fix = SolveToa2D(v[k].obs.data(), static_cast<int>(v[k].obs.size()), 1.0, so);
  }
  return v;
}

void RunEstimator(benchmark::State& state, bool moving) {
  const std::vector<Input> in = MakeInputs(moving);
  ItemEstimatorOptions o;
  o.height = 1.0;
  ItemEstimator item(o, nullptr, nullptr);
  double t = 0.0;
  size_t i = 0;
  for (auto _ : state) {
    t += 0.1;
    const Input& x = in[i];
    benchmark::DoNotOptimize(
        item.Push(t, x.fix, x.obs.data(), static_cast<int>(x.obs.size()), x.ids.data()));
    i = (i + 1) % in.size();
  }
  state.counters["moving"] = item.state() == ItemEstimator::State::kMoving ? 1 : 0;
  state.SetItemsProcessed(state.iterations());
}
void BM_ItemEstimatorAtRest(benchmark::State& state) { RunEstimator(state, false); }
void BM_ItemEstimatorMoving(benchmark::State& state) { RunEstimator(state, true); }
BENCHMARK(BM_ItemEstimatorAtRest);
BENCHMARK(BM_ItemEstimatorMoving);

// A hall with 8 anchors and 1000 tags of `kind`, standing or walking circles.
void RunEngine(benchmark::State& state, TagKind kind, bool moving) {
  Site site;
  site.bounds_min = Vec2(0, 0);
  site.bounds_max = Vec2(20, 14);
  const std::vector<Vec3> anchors = Anchors();
  for (size_t i = 0; i < anchors.size(); ++i) {
    site.anchors.push_back(Anchor{"A" + std::to_string(i), anchors[i], 0.0});
  }
  constexpr int kTags = 1000;
  std::mt19937_64 rng(2);
  std::uniform_real_distribution<double> ux(3.0, 17.0), uy(3.0, 11.0);
  std::normal_distribution<double> noise(0.0, kSigma);
  std::vector<Vec2> home(kTags);
  for (int j = 0; j < kTags; ++j) {
    TagInfo info;
    info.id = "t" + std::to_string(j);
    info.kind = kind;
    site.tags.push_back(info);
    home[static_cast<size_t>(j)] = Vec2(ux(rng), uy(rng));
  }
  Engine engine(site);
  // Precomputed reports: 16 epochs per tag, replayed with advancing t.
  constexpr int kEpochs = 16;
  std::vector<RangeEpoch> reports(static_cast<size_t>(kTags) * kEpochs);
  for (int k = 0; k < kEpochs; ++k) {
    for (int j = 0; j < kTags; ++j) {
      RangeEpoch& e = reports[static_cast<size_t>(k * kTags + j)];
      e.tag = site.tags[static_cast<size_t>(j)].id;
      const double a = 0.3 * 0.1 * k;
      const Vec2 h = home[static_cast<size_t>(j)];
      const Vec3 p = moving ? Vec3(h.x() + 1.5 * std::cos(a), h.y() + 1.5 * std::sin(a), 1.0)
                            : Vec3(h.x(), h.y(), 1.0);
      for (size_t i = 0; i < anchors.size(); ++i) {
        e.ranges.push_back(Range{site.anchors[i].id, (p - anchors[i]).norm() + noise(rng), {}, {}});
      }
    }
  }
  EngineOutput out;
  double t = 0.0;
  size_t i = 0;
  for (auto _ : state) {
    RangeEpoch& e = reports[i];
    const int round = static_cast<int>(i / kTags);
    e.t = t + 0.1 * round;
    out.fixes.clear();
    out.events.clear();
    benchmark::DoNotOptimize(engine.Push(e, e.t, &out));
    if (++i == reports.size()) {
      i = 0;
      t += 0.1 * kEpochs;
    }
  }
  state.SetItemsProcessed(state.iterations());
}
void BM_EngineItemReportAtRest(benchmark::State& state) { RunEngine(state, TagKind::kItem, false); }
void BM_EngineItemReportMoving(benchmark::State& state) { RunEngine(state, TagKind::kItem, true); }
void BM_EnginePersonReportMoving(benchmark::State& state) {
  RunEngine(state, TagKind::kPerson, true);
}
BENCHMARK(BM_EngineItemReportAtRest);
BENCHMARK(BM_EngineItemReportMoving);
BENCHMARK(BM_EnginePersonReportMoving);

}  // namespace
}  // namespace rtls::core

BENCHMARK_MAIN();
