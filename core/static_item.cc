#include "core/static_item.h"

#include <Eigen/Dense>
#include <algorithm>
#include <cmath>
#include <utility>

#include "core/site_geometry.h"

namespace rtls::core {

StaticItemEstimator::StaticItemEstimator(StaticItemOptions options)
    : options_(std::move(options)), rng_(options_.seed) {
  options_.move_window = std::max(options_.move_window, 1);
  options_.move_votes = std::clamp(options_.move_votes, 1, options_.move_window);
  options_.settle_fixes = std::max(options_.settle_fixes, 2);
  options_.max_epochs = std::max(options_.max_epochs, 1);
  options_.solve_every = std::max(options_.solve_every, 1);
}

double StaticItemEstimator::Mahalanobis2(const Solution& fix, const Vec3& pos, const Mat3& cov) const {
  const Vec2 e = (fix.pos - pos).head<2>();
  const double floor2 = options_.sigma_floor * options_.sigma_floor;
  const Mat2 s = fix.cov.topLeftCorner<2, 2>() + cov.topLeftCorner<2, 2>() + floor2 * Mat2::Identity();
  const double det = s.determinant();
  if (!(det > 0.0) || !std::isfinite(det)) return e.squaredNorm() / std::max(floor2, 1e-12);
  return e.dot(s.inverse() * e);
}

StaticItemEstimator::State StaticItemEstimator::Push(double t, const Solution& fix,
                                                     const std::vector<RangeObservation>& ranges) {
  if (!fix.ok() || !fix.pos.allFinite() || !fix.cov.allFinite()) return state_;
  const double k2 = options_.move_k * options_.move_k;
  if (state_ == State::kSettling) {
    settle_.push_back(Pending{t, fix, ranges, false});
    while (static_cast<int>(settle_.size()) > options_.settle_fixes) settle_.pop_front();
    TrySettle();
    return state_;
  }

  const bool away = Mahalanobis2(fix, pos_, cov_) > k2;
  window_.push_back(Pending{t, fix, ranges, away});
  int votes = 0;
  for (const auto& p : window_) votes += p.away ? 1 : 0;
  if (votes >= options_.move_votes) {
    // Moved: the dwell ends with what it had; the fixes that voted away may already be the item at
    // its next place, so they seed the settling.
    ++moves_;
    state_ = State::kSettling;
    settle_.clear();
    for (auto& p : window_) {
      if (p.away) settle_.push_back(std::move(p));
    }
    window_.clear();
    while (static_cast<int>(settle_.size()) > options_.settle_fixes) settle_.pop_front();
    TrySettle();
    return state_;
  }
  // A fix leaving the window without a move was the dwell's after all (outliers included: the
  // batch's robust loss takes care of them).
  while (static_cast<int>(window_.size()) >= options_.move_window) {
    AddEpoch(window_.front().ranges);
    window_.pop_front();
  }
  if (since_solve_ >= options_.solve_every) Solve();
  return state_;
}

void StaticItemEstimator::TrySettle() {
  if (static_cast<int>(settle_.size()) < options_.settle_fixes) return;
  Vec3 mean = Vec3::Zero();
  for (const auto& p : settle_) mean += p.fix.pos;
  mean /= static_cast<double>(settle_.size());
  const double k2 = options_.move_k * options_.move_k;
  for (const auto& p : settle_) {
    if (Mahalanobis2(p.fix, mean, Mat3::Zero()) > k2) return;
  }
  StartDwell();
}

void StaticItemEstimator::StartDwell() {
  state_ = State::kDwelling;
  kept_.clear();
  window_.clear();
  dwell_seen_ = 0;
  since_solve_ = 0;
  batch_ = StaticEstimate{};
  since_ = settle_.front().t;
  // Until the first batch solve, the settled fixes' mean and its covariance stand in.
  Vec3 mean = Vec3::Zero();
  Mat3 cov = Mat3::Zero();
  for (const auto& p : settle_) {
    mean += p.fix.pos;
    cov += p.fix.cov;
  }
  const double n = static_cast<double>(settle_.size());
  pos_ = mean / n;
  cov_ = cov / (n * n);
  have_estimate_ = true;
  for (const auto& p : settle_) AddEpoch(p.ranges);
  settle_.clear();
  Solve();
}

void StaticItemEstimator::AddEpoch(const std::vector<RangeObservation>& ranges) {
  if (ranges.empty()) return;
  ++dwell_seen_;
  ++since_solve_;
  const auto cap = static_cast<std::size_t>(options_.max_epochs);
  if (kept_.size() < cap) {
    kept_.push_back(ranges);
    return;
  }
  // Reservoir sampling (Algorithm R): epoch number n replaces a kept one with probability cap / n.
  const std::uint64_t j = rng_() % static_cast<std::uint64_t>(dwell_seen_);
  if (j < cap) kept_[static_cast<std::size_t>(j)] = ranges;
}

void StaticItemEstimator::Solve() {
  since_solve_ = 0;
  if (kept_.empty()) return;
  const Vec3 start = pos_;
  const StaticEstimate est = EstimateStaticPosition(kept_, options_.height, options_.batch, &start);
  if (!est.ok()) return;  // keep the previous estimate; the next solve may have more to go on
  batch_ = est;
  pos_ = est.pos;
  cov_ = est.cov;
}

void StaticItemEstimator::Flush() {
  if (state_ == State::kDwelling) {
    for (const auto& p : window_) {
      if (!p.away) AddEpoch(p.ranges);
    }
    std::deque<Pending> away;
    for (auto& p : window_) {
      if (p.away) away.push_back(std::move(p));
    }
    window_ = std::move(away);
    Solve();
  }
}

std::optional<ItemEstimate> StaticItemEstimator::Estimate(const Site* site) const {
  if (!have_estimate_) return std::nullopt;
  ItemEstimate e;
  e.pos = pos_;
  e.sigma = std::sqrt(std::max(0.0, 0.5 * (cov_(0, 0) + cov_(1, 1))));
  e.since = since_;
  if (site != nullptr) {
    e.shelf = ShelfOf(*site, pos_.head<2>(), options_.shelf_max_distance);
    if (const Zone* z = ZoneAt(*site, pos_.head<2>())) e.zone = z->id;
  }
  return e;
}

std::string ShelfOf(const Site& site, const Vec2& p, double max_distance) {
  const ShelfProximity near = NearestShelf(site, p);
  if (near.shelf == nullptr || !(near.distance <= max_distance)) return std::string();
  return near.shelf->id;
}

}  // namespace rtls::core
