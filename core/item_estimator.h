// Items (goods that stand still most of the time): one ItemEstimator per item tag, O(1) work and
// bounded memory per report, robust to racks in the way.
//
// At rest (a dwell) the estimator keeps, per anchor link, running robust statistics of the range
// (count, Huber-clipped mean, spread, how often the receiver hinted NLOS): the dwell's ranges are
// summarised by the links' means, and the dwell position is the weighted least-squares fit
//   m_i = |p - a_i| + e_i,   e_i ~ N(0, s_i^2 / n_i)          (m_i: link i's mean of n_i ranges)
// which for Gaussian ranges is the batch maximum-likelihood estimate over every epoch of the dwell,
// its covariance (J^T W J)^-1 the batch Cramer-Rao bound of the links kept. It is re-solved (a few
// Gauss-Newton steps over <= max_links links) every epoch while the dwell is young, then every
// `solve_every` epochs: the cost per report is O(links), whatever the dwell's length.
//
// NLOS per link: a link whose straight path crosses a rack (LosIndex, rechecked when the estimate
// moves) unless its ranges stay as tight as the radio's, whose receiver hints NLOS (rssi -
// fp_rssi) on more than `hint_share` of its ranges, or whose mean stays biased against the fit of
// the others (> bias_z standard errors and > bias_min) is dropped while enough clean links remain
// (3 for x, y; 4 for x, y, z), else kept with the sigma of a biased link (nlos_sigma, which does
// not shrink with n).
//
// Moves: a CUSUM on each epoch's ranges against their links' own dwell means (not against the
// position fit, so a biased but steady NLOS link still testifies). With z_i = (r_i - m_i) / s_i
// (clipped to +-z_clip) and j_i the horizontal unit vector from link i's anchor over s_i, the
// chi^2 that the best horizontal displacement d explains, z_i ~ j_i . d, is
//   T = b^T A^-1 b,  A = sum_i j_i j_i^T,  b = sum_i j_i z_i      (~ chi^2(2) at rest);
//   g = min over i of T without link i (a move shifts the links coherently, a reflection one),
//   S = max(0, S + g - drift), move: S > h.
// A moved item is `moving` (its single-epoch fixes); it gets a new dwell once its fixes of the last
// `settle_time` s agree with their mean. States: settling (a dwell younger than rest_time s),
// at_rest, moving. The item has an estimate from its first fix on.
//
// Height: with a declared height x, y are solved at it; without one (and solve_height) the dwell
// solves z too, bounded below the anchors, when >= 4 clean links are kept. item.level comes from
// that z (or the declared height) and the nearest shelf's `levels`.
//
// Pure: time comes in with each call; not thread safe (one estimator per tag, on the engine's
// worker).
#pragma once

#include <optional>
#include <string>
#include <vector>

#include "core/item_estimate.h"
#include "core/site.h"
#include "core/site_geometry.h"
#include "core/solution.h"
#include "core/toa_solver.h"

namespace rtls::core {

struct ItemEstimatorOptions {
  std::optional<double> height;  // declared height: x, y are solved at it
  double start_height = 1.0;     // m, z to start from without a declared height
  bool solve_height = true;      // without a declared height, the dwell solves z as well
  double range_sigma = 0.05;     // m, one range's sigma (the site's radio)
  // Move test (see the top of the file): the displacement statistic's CUSUM.
  double cusum_drift = 6.0;
  double cusum_threshold = 24.0;
  double z_clip = 6.0;
  int test_min_n = 3;  // a link's ranges before it testifies
  // The same for a link through a rack: a reflection's spread shows only after a few ranges, and
  // before that a reflected range would count as a move.
  int test_min_n_blocked = 5;
  // Settling after a move.
  double settle_time = 1.0;  // s of consistent fixes that start a dwell
  int settle_min_fixes = 3;
  double settle_k = 3.0;      // Mahalanobis distance of a fix from the window's mean
  double sigma_floor = 0.05;  // m added to a fix's covariance in that test
  double rest_time = 2.0;     // s of dwell before the item is at_rest
  // The dwell's solve.
  int young_epochs = 20;    // solve every epoch for the dwell's first epochs
  int solve_every = 10;     // then every this many epochs
  int max_links = 24;       // links remembered per dwell (the least recently heard goes)
  double nlos_sigma = 0.3;  // m, sigma of a suspect link kept for want of clean ones
  double hint_share = 0.5;  // share of hinted ranges that makes a link suspect
  // A link through a rack counts as clean once it has tight_min_n ranges whose spread is at most
  // tight_spread x range_sigma (the direct path gets through; the residual test judges its delay).
  double tight_spread = 1.5;
  int tight_min_n = 10;
  double bias_z = 5.0;         // standard errors of a link's mean residual that make it biased
  double bias_min = 0.03;      // m, and at least this much
  double bias_floor = 0.01;    // m added to a mean's standard error in the bias test
  double los_recheck = 0.25;   // m the estimate moves before line of sight is rechecked
  double z_prior_sigma = 2.0;  // m, the weak prior on z around start_height
  // m: a dwell fit on clean links only whose horizontal sigma is above this (a degenerate
  // geometry) takes the suspect links in as well, at nlos_sigma.
  double degenerate_sigma = 0.05;
  // Where the item is.
  double shelf_max_distance = 2.0;  // m
  double level_tolerance = 0.15;    // m below a level's height that still counts as on it
};

class ItemEstimator {
 public:
  enum class State { kSettling, kAtRest, kMoving };

  // `site` and `los` (both optional) must outlive the estimator: shelf, zone and level need the
  // site, the line-of-sight check the index.
  ItemEstimator(ItemEstimatorOptions options, const Site* site, const LosIndex* los);

  // One epoch at time t (s): its single-epoch fix and the n bias-corrected ranges it came from;
  // anchor_ids[i] identifies range i's anchor (nullptr: by position). A fix that is not ok starts
  // nothing and moves nothing, but its ranges still count for a dwell.
  State Push(double t, const Solution& fix, const RangeObservation* ranges, int n,
             const int* anchor_ids = nullptr);

  State state() const { return state_; }
  bool has_estimate() const { return have_; }
  // The current estimate (shelf, zone, level included); nullopt before the first fix.
  std::optional<ItemEstimate> Estimate() const;
  const Vec3& position() const { return pos_; }
  // The height the item's single-epoch fixes should be solved at: declared, else the dwell's
  // solved z, else start_height.
  double SolveHeight() const {
    return options_.height ? *options_.height : (have_z_ ? pos_.z() : options_.start_height);
  }
  const std::optional<int>& level() const { return level_; }  // as Estimate()'s level
  const Mat3& covariance() const { return cov_; }  // of pos, m^2 (the dwell's: the kept links' CRB)
  int moves() const { return moves_; }
  int kept_links() const { return kept_; }  // links the last dwell solve used (clean ones)
  int links() const { return static_cast<int>(links_.size()); }  // links the dwell remembers
  int dwell_epochs() const { return dwell_epochs_; }
  double cusum() const { return cusum_; }

 private:
  struct Link {
    int id = -1;
    Vec3 anchor = Vec3::Zero();
    int n = 0;
    double mean = 0.0;
    double m2 = 0.0;  // Welford's sum of squared deviations (of the clipped ranges)
    int hints = 0;
    double last_t = 0.0;
    bool blocked = false;  // the straight path crosses a rack (at the estimate)
    bool biased = false;   // dropped by the residual test for the rest of the dwell
    double Spread(double floor) const;
  };
  struct RecentFix {  // compact: only the horizontal covariance is tested
    double t;
    Vec3 pos;
    double cxx, cxy, cyy;
  };

  Link* FindOrAddLink(int id, const Vec3& anchor, double t);
  void StartDwell(double t, const Vec3& pos, const Mat3& cov);
  bool FitRanges(const RangeObservation* ranges, int n, Vec3* pos, Mat3* cov) const;
  void BeginMove(double t, const Solution* fix);
  bool TrySettle(double t);
  double MoveStatistic(const RangeObservation* ranges, int n, const int* ids) const;
  void AddRanges(double t, const RangeObservation* ranges, int n, const int* ids);
  void CheckLineOfSight();
  void Solve();
  void UpdatePlace();

  ItemEstimatorOptions options_;
  const Site* site_;
  const LosIndex* los_;
  State state_ = State::kSettling;
  bool have_ = false;
  bool have_z_ = false;  // pos_.z() was solved (not declared, not assumed)
  Vec3 pos_ = Vec3::Zero();
  Mat3 cov_ = Mat3::Zero();
  double since_ = 0.0;
  int moves_ = 0;
  // Dwell.
  std::vector<Link> links_;  // <= max_links
  int dwell_epochs_ = 0;
  int since_solve_ = 0;
  int kept_ = 0;
  double cusum_ = 0.0;
  Vec3 los_at_ = Vec3::Constant(1e300);
  // Moving: the recent fixes (a ring of at most kRecent, oldest first; allocated at the first move,
  // so that the many items that never move carry none).
  static constexpr int kRecent = 24;
  std::vector<RecentFix> recent_;
  int recent_head_ = 0;
  int recent_size_ = 0;
  // Where: recomputed when pos_ moves more than a centimetre or two.
  Vec3 place_at_ = Vec3::Constant(1e300);
  std::string shelf_;
  std::string zone_;
  std::optional<int> level_;
};

const char* ItemStateName(ItemEstimator::State state);  // "settling", "at_rest", "moving"

// The level of shelf `shelf` an item at height z stands on: the highest k with levels[k] <=
// z + tolerance (0 below the first); nullopt when the shelf lists no levels.
std::optional<int> ShelfLevel(const Shelf& shelf, double z, double tolerance);

}  // namespace rtls::core
