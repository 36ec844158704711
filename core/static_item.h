// Static items: goods that stand still most of the time. Per tag, a StaticItemEstimator watches the
// single-epoch fixes, tells a dwell from a move, and while the item dwells pools the dwell's range
// epochs into one robust batch problem (core/batch/static_batch.h) for a position far better than
// any single fix, with its covariance.
//
// Dwell vs moved: each fix is compared with the dwell's estimate by its Mahalanobis distance under
// (fix cov + estimate cov + floor^2 I); when `move_votes` of the last `move_window` fixes lie beyond
// `move_k`, the dwell ends (one NLOS fix never does it). A new dwell starts once `settle_fixes`
// consecutive fixes agree with their mean within the same test. While dwelling, at most
// `max_epochs` epochs are kept (a seeded reservoir sample, so a long dwell stays a uniform sample)
// and the batch is re-solved every `solve_every` new epochs.
//
// Pure: time comes in with each call; not thread safe (one estimator per tag, on the engine's worker).
#pragma once

#include <cstdint>
#include <deque>
#include <optional>
#include <random>
#include <string>
#include <vector>

#include "core/batch/static_batch.h"
#include "core/site.h"
#include "core/solution.h"
#include "core/toa_solver.h"

namespace rtls::core {

// A static item's latest estimate (CONTRACT.md `item`).
struct ItemEstimate {
  Vec3 pos = Vec3::Zero();
  double sigma = 0.0;  // m, horizontal 1-sigma (sqrt of the covariance's mean eigenvalue)
  double since = 0.0;  // s, start of the current dwell
  std::string shelf;   // "" when none is near
  std::string zone;    // "" when none
  // CONTRACT v1.1: "settling" | "at_rest" | "moving", and the shelf level index from the floor
  // (nullopt: no shelf, or the shelf lists no levels).
  std::string state = "at_rest";
  std::optional<int> level;
};


struct StaticItemOptions {
  std::optional<double> height;  // solve x, y at this z (items are solved in 2D as a rule)
  double move_k = 4.0;           // Mahalanobis distance beyond which a fix votes "moved"
  double sigma_floor = 0.05;     // m added to both covariances: real fixes scatter more than theirs say
  int move_window = 8;           // fixes in the voting window
  int move_votes = 5;            // votes in the window that end the dwell
  int settle_fixes = 10;         // consecutive consistent fixes that start a dwell
  int max_epochs = 300;          // range epochs kept per dwell
  int solve_every = 25;          // new epochs between batch solves
  double shelf_max_distance = 2.0;  // m: a farther shelf is not the item's
  StaticOptions batch;
  std::uint64_t seed = 1;        // the reservoir's random stream
};

class StaticItemEstimator {
 public:
  enum class State { kSettling, kDwelling };

  explicit StaticItemEstimator(StaticItemOptions options = {});

  // One epoch of the item at time t (s): its single-epoch fix and the (bias-corrected) ranges it came
  // from. A fix that is not ok is ignored. Returns the state afterwards.
  State Push(double t, const Solution& fix, const std::vector<RangeObservation>& ranges);
  // Solves the batch now with what the dwell holds (Push does it every solve_every epochs).
  void Flush();

  State state() const { return state_; }
  // The current (or last) dwell's estimate, with shelf and zone when a site is given; nullopt before
  // the first dwell.
  std::optional<ItemEstimate> Estimate(const Site* site = nullptr) const;
  // The last batch solve of the current dwell (status kInvalidInput before one).
  const StaticEstimate& batch() const { return batch_; }
  const std::vector<std::vector<RangeObservation>>& kept_epochs() const { return kept_; }
  int dwell_epochs() const { return dwell_seen_; }  // epochs offered to the current dwell
  int moves() const { return moves_; }              // dwells ended by a move

 private:
  struct Pending {
    double t;
    Solution fix;
    std::vector<RangeObservation> ranges;
    bool away;  // voted "moved"
  };
  double Mahalanobis2(const Solution& fix, const Vec3& pos, const Mat3& cov) const;
  void TrySettle();
  void StartDwell();
  void AddEpoch(const std::vector<RangeObservation>& ranges);
  void Solve();

  StaticItemOptions options_;
  State state_ = State::kSettling;
  std::mt19937_64 rng_;
  std::deque<Pending> settle_;  // settling: the last fixes
  std::deque<Pending> window_;  // dwelling: the voting window
  std::vector<std::vector<RangeObservation>> kept_;
  int dwell_seen_ = 0;
  int since_solve_ = 0;
  int moves_ = 0;
  bool have_estimate_ = false;
  Vec3 pos_ = Vec3::Zero();
  Mat3 cov_ = Mat3::Zero();
  double since_ = 0.0;
  StaticEstimate batch_;
};

// The shelf an item at p belongs to: the nearest footprint within max_distance, or "" (uses
// core/site_geometry.h).
std::string ShelfOf(const Site& site, const Vec2& p, double max_distance);

}  // namespace rtls::core
