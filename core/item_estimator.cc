#include "core/item_estimator.h"

#include <Eigen/Dense>
#include <algorithm>
#include <array>
#include <cmath>
#include <utility>

namespace rtls::core {
namespace {

double Clamp(double v, double lo, double hi) { return std::max(lo, std::min(hi, v)); }

}  // namespace

const char* ItemStateName(ItemEstimator::State state) {
  switch (state) {
    case ItemEstimator::State::kSettling:
      return "settling";
    case ItemEstimator::State::kAtRest:
      return "at_rest";
    case ItemEstimator::State::kMoving:
      return "moving";
  }
  return "settling";
}

std::optional<int> ShelfLevel(const Shelf& shelf, double z, double tolerance) {
  if (shelf.levels.empty() || !std::isfinite(z)) return std::nullopt;
  int level = 0;
  for (size_t k = 0; k < shelf.levels.size(); ++k) {
    if (shelf.levels[k] <= z + tolerance) level = static_cast<int>(k);
  }
  return level;
}

// The link's spread, shrunk towards the radio's sigma (2 floor) by 5 pseudo-ranges, so that a few
// close ranges do not make a tiny spread that the next one tests against.
double ItemEstimator::Link::Spread(double floor) const {
  constexpr double kPrior = 5.0;
  const double sigma2 = 4.0 * floor * floor;
  const double dof = std::max(0, n - 1);
  return std::max(floor, std::sqrt((kPrior * sigma2 + m2) / (kPrior + dof)));
}

ItemEstimator::ItemEstimator(ItemEstimatorOptions options, const Site* site, const LosIndex* los)
    : options_(std::move(options)), site_(site), los_(los) {
  options_.max_links = std::clamp(options_.max_links, 3, kMaxAnchorsPerEpoch);
  options_.solve_every = std::max(options_.solve_every, 1);
  options_.settle_min_fixes = std::clamp(options_.settle_min_fixes, 2, kRecent);
  options_.range_sigma = options_.range_sigma > 0.0 ? options_.range_sigma : 0.05;
}

std::optional<ItemEstimate> ItemEstimator::Estimate() const {
  if (!have_) return std::nullopt;
  ItemEstimate e;
  e.pos = pos_;
  e.sigma = std::sqrt(std::max(0.0, 0.5 * (cov_(0, 0) + cov_(1, 1))));
  e.since = since_;
  e.shelf = shelf_;
  e.zone = zone_;
  e.state = ItemStateName(state_);
  e.level = level_;
  return e;
}

ItemEstimator::State ItemEstimator::Push(double t, const Solution& fix,
                                         const RangeObservation* ranges, int n,
                                         const int* anchor_ids) {
  if (!std::isfinite(t)) return state_;
  // An epoch whose own fix failed (too few anchors, or the solver's height is not the item's)
  // still carries ranges the dwell can use; a move and the first estimate need the fix.
  const bool fix_ok = fix.ok() && fix.pos.allFinite() && fix.cov.allFinite();
  if (!have_) {
    // The first fix: a dwell starts here (items mostly stand); the move test ends it if not.
    // Without one (the solver's height is not the item's), the ranges' own fit starts it.
    Vec3 start = fix.pos;
    Mat3 cov = fix.cov;
    if (!fix_ok && !FitRanges(ranges, n, &start, &cov)) return state_;
    have_ = true;
    StartDwell(t, start, cov);
  } else if (state_ != State::kMoving) {
    const double g = MoveStatistic(ranges, n, anchor_ids);
    cusum_ = std::max(0.0, cusum_ + g - options_.cusum_drift);
    if (cusum_ > options_.cusum_threshold) {
      BeginMove(t, fix_ok ? &fix : nullptr);
      UpdatePlace();
      return state_;
    }
  }

  if (state_ == State::kMoving) {
    if (!fix_ok) return state_;
    RecentFix& r = recent_[static_cast<size_t>((recent_head_ + recent_size_) % kRecent)];
    r = RecentFix{t, fix.pos, fix.cov(0, 0), fix.cov(0, 1), fix.cov(1, 1)};
    if (recent_size_ < kRecent) {
      ++recent_size_;
    } else {
      recent_head_ = (recent_head_ + 1) % kRecent;
    }
    pos_ = fix.pos;
    cov_ = fix.cov;
    if (!TrySettle(t)) {
      UpdatePlace();
      return state_;
    }
  }

  AddRanges(t, ranges, n, anchor_ids);
  ++dwell_epochs_;
  ++since_solve_;
  if (since_solve_ >= (dwell_epochs_ <= options_.young_epochs ? 1 : options_.solve_every)) Solve();
  if (state_ == State::kSettling && t - since_ >= options_.rest_time) state_ = State::kAtRest;
  UpdatePlace();
  return state_;
}

bool ItemEstimator::FitRanges(const RangeObservation* ranges, int n, Vec3* pos, Mat3* cov) const {
  const bool three_d = !options_.height && options_.solve_height;
  const int dim = three_d ? 3 : 2;
  if (n < dim + 1) return false;
  Vec3 p = Vec3::Zero();
  double zmax = 1e300;
  for (int i = 0; i < n; ++i) {
    p += ranges[i].anchor;
    zmax = std::min(zmax, ranges[i].anchor.z() - 0.2);
  }
  p /= n;
  // Off the anchors' centroid: anchors in one line leave the fit no gradient across it there.
  p += Vec3(0.5, 0.5, 0.0);
  p.z() = options_.height ? *options_.height : options_.start_height;
  Eigen::Matrix3d h = Eigen::Matrix3d::Identity();
  double ss = 0.0;
  for (int it = 0; it < 15; ++it) {
    h.setZero();
    Vec3 g = Vec3::Zero();
    ss = 0.0;
    for (int i = 0; i < n; ++i) {
      const Vec3 d = p - ranges[i].anchor;
      const double dist = d.norm();
      if (!(dist > 1e-6)) continue;
      Vec3 j = d / dist;
      if (!three_d) j.z() = 0.0;
      const double e = ranges[i].range - dist;
      h += j * j.transpose();
      g += j * e;
      ss += e * e;
    }
    if (!three_d) h(2, 2) = 1.0;
    Eigen::LDLT<Eigen::Matrix3d> ldlt(h + 1e-6 * Eigen::Matrix3d::Identity());
    const Vec3 step = ldlt.solve(g);
    if (!step.allFinite()) return false;
    p += step;
    if (three_d) p.z() = Clamp(p.z(), 0.0, zmax);
    if (step.norm() < 1e-4) break;
  }
  const double rms = std::sqrt(ss / n);
  if (!p.allFinite() || !(rms < 0.5)) return false;
  const double s2 = std::max(rms * rms, options_.range_sigma * options_.range_sigma);
  *pos = p;
  *cov = Mat3::Zero();
  cov->topLeftCorner<2, 2>() = s2 * h.topLeftCorner<2, 2>().inverse();
  return cov->allFinite();
}

void ItemEstimator::StartDwell(double t, const Vec3& pos, const Mat3& cov) {
  state_ = State::kSettling;
  since_ = t;
  const double z = pos_.z();
  pos_ = pos;
  // z: the declared height, else the last solved one (an item set down on another level is
  // re-solved by the dwell), else where items start.
  if (options_.height) {
    pos_.z() = *options_.height;
  } else {
    pos_.z() = have_z_ ? z : options_.start_height;
  }
  cov_ = cov;
  links_.clear();
  dwell_epochs_ = 0;
  since_solve_ = 0;
  kept_ = 0;
  cusum_ = 0.0;
  los_at_ = Vec3::Constant(1e300);
  recent_size_ = 0;
  recent_head_ = 0;
}

void ItemEstimator::BeginMove(double t, const Solution* fix) {
  ++moves_;
  state_ = State::kMoving;
  since_ = t;
  cusum_ = 0.0;
  links_.clear();
  if (recent_.empty()) recent_.resize(kRecent);
  recent_head_ = 0;
  recent_size_ = 0;
  if (fix == nullptr) return;  // the last estimate stands until the next fix
  pos_ = fix->pos;
  cov_ = fix->cov;
  recent_[0] = RecentFix{t, fix->pos, fix->cov(0, 0), fix->cov(0, 1), fix->cov(1, 1)};
  recent_size_ = 1;
}

// Moving -> dwell: the fixes of the last settle_time s (at least settle_min_fixes) all lie within
// settle_k of their mean under (fix cov + floor^2).
bool ItemEstimator::TrySettle(double t) {
  if (recent_size_ < options_.settle_min_fixes) return false;
  const auto at = [&](int k) -> const RecentFix& {
    return recent_[static_cast<size_t>((recent_head_ + k) % kRecent)];
  };
  // The window: the newest fixes back to settle_time before t.
  int first = recent_size_ - 1;
  while (first > 0 && t - at(first - 1).t <= options_.settle_time) --first;
  const int count = recent_size_ - first;
  if (count < options_.settle_min_fixes) return false;
  // Not yet settle_time covered: wait, unless the ring is full (a fast rate: its fixes suffice).
  if (t - at(first).t < 0.8 * options_.settle_time && recent_size_ < kRecent) return false;
  Vec2 mean = Vec2::Zero();
  for (int k = first; k < recent_size_; ++k) mean += at(k).pos.head<2>();
  mean /= static_cast<double>(count);
  const double floor2 = options_.sigma_floor * options_.sigma_floor;
  const double k2 = options_.settle_k * options_.settle_k;
  for (int k = first; k < recent_size_; ++k) {
    const Vec2 e = at(k).pos.head<2>() - mean;
    Mat2 s;
    s << at(k).cxx + floor2, at(k).cxy, at(k).cxy, at(k).cyy + floor2;
    const double det = s.determinant();
    const double d2 = det > 0.0 ? e.dot(s.inverse() * e) : e.squaredNorm() / floor2;
    if (!(d2 <= k2)) return false;
  }
  Vec3 pos = at(recent_size_ - 1).pos;
  pos.head<2>() = mean;
  Mat3 cov = Mat3::Zero();
  cov(0, 0) = at(recent_size_ - 1).cxx / count;
  cov(0, 1) = cov(1, 0) = at(recent_size_ - 1).cxy / count;
  cov(1, 1) = at(recent_size_ - 1).cyy / count;
  StartDwell(at(first).t, pos, cov);
  return true;
}

double ItemEstimator::MoveStatistic(const RangeObservation* ranges, int n, const int* ids) const {
  // Per tested link: its clipped z and the direction its range changes with a horizontal
  // displacement (the unit vector from its anchor, scaled by 1 / its standard deviation).
  std::array<Vec2, kMaxAnchorsPerEpoch> j;
  std::array<double, kMaxAnchorsPerEpoch> z;
  int k = 0;
  for (int i = 0; i < n && k < kMaxAnchorsPerEpoch; ++i) {
    const int id = ids ? ids[i] : -1;
    for (const Link& l : links_) {
      const bool same = ids ? l.id == id : l.anchor == ranges[i].anchor;
      if (!same) continue;
      const Vec3 d = pos_ - l.anchor;
      const double dist = d.norm();
      const int min_n = l.blocked ? options_.test_min_n_blocked : options_.test_min_n;
      if (l.n >= min_n && dist > 1e-6) {
        const double s = l.Spread(0.5 * options_.range_sigma) * std::sqrt(1.0 + 1.0 / l.n);
        z[static_cast<size_t>(k)] =
            Clamp((ranges[i].range - l.mean) / s, -options_.z_clip, options_.z_clip);
        j[static_cast<size_t>(k)] = d.head<2>() / (dist * s);
        ++k;
      }
      break;
    }
  }
  if (k < 3) return 0.0;
  // The displacement test: the chi^2 the best horizontal displacement explains,
  // T = b^T A^-1 b with A = sum j j^T, b = sum j z (~ chi^2(2) at rest). A move shifts the links
  // coherently; a reflection shifts one. So the statistic is the smallest T with one link left
  // out: no single link can raise it.
  Mat2 a = Mat2::Zero();
  Vec2 b = Vec2::Zero();
  for (int i = 0; i < k; ++i) {
    a += j[static_cast<size_t>(i)] * j[static_cast<size_t>(i)].transpose();
    b += j[static_cast<size_t>(i)] * z[static_cast<size_t>(i)];
  }
  double t_min = 1e300;
  for (int i = 0; i < k; ++i) {
    const Vec2& ji = j[static_cast<size_t>(i)];
    const Mat2 ai = a - ji * ji.transpose();
    const Vec2 bi = b - ji * z[static_cast<size_t>(i)];
    const double det = ai.determinant();
    // Without link i the others may not see a displacement at all (too few, in one line): that
    // leave-one-out says nothing, and the others decide.
    if (!(det > 1e-9 * ai.trace() * ai.trace())) continue;
    Mat2 inv;
    inv << ai(1, 1), -ai(0, 1), -ai(1, 0), ai(0, 0);
    t_min = std::min(t_min, bi.dot(inv * bi) / det);
  }
  return t_min < 1e300 ? t_min : 0.0;
}

ItemEstimator::Link* ItemEstimator::FindOrAddLink(int id, const Vec3& anchor, double t) {
  for (Link& l : links_) {
    if (id >= 0 ? l.id == id : l.anchor == anchor) return &l;
  }
  Link* slot = nullptr;
  if (static_cast<int>(links_.size()) < options_.max_links) {
    links_.emplace_back();
    slot = &links_.back();
  } else {
    // Full: the least recently heard link makes room (bounded memory per item).
    slot = &*std::min_element(links_.begin(), links_.end(),
                              [](const Link& a, const Link& b) { return a.last_t < b.last_t; });
    *slot = Link();
  }
  slot->id = id;
  slot->anchor = anchor;
  slot->last_t = t;
  slot->blocked = los_ != nullptr && !los_->empty() && los_->Blocked(anchor, pos_);
  return slot;
}

void ItemEstimator::AddRanges(double t, const RangeObservation* ranges, int n, const int* ids) {
  const double floor = 0.5 * options_.range_sigma;
  for (int i = 0; i < n; ++i) {
    const RangeObservation& o = ranges[i];
    if (!std::isfinite(o.range)) continue;
    Link& l = *FindOrAddLink(ids ? ids[i] : -1, o.anchor, t);
    l.last_t = t;
    if (o.nlos_hint) ++l.hints;
    double r = o.range;
    if (l.n >= 5) {
      // Huber: a range far from the link's mean moves it by at most c (a reflection's spike).
      const double c = 3.0 * l.Spread(floor);
      r = Clamp(r, l.mean - c, l.mean + c);
    }
    ++l.n;
    const double d = r - l.mean;
    l.mean += d / l.n;
    l.m2 += d * (r - l.mean);
  }
}

void ItemEstimator::CheckLineOfSight() {
  if (los_ == nullptr || los_->empty()) return;
  if ((pos_ - los_at_).norm() < options_.los_recheck) return;
  los_at_ = pos_;
  for (Link& l : links_) l.blocked = los_->Blocked(l.anchor, pos_);
}

void ItemEstimator::Solve() {
  since_solve_ = 0;
  CheckLineOfSight();
  const double floor = 0.5 * options_.range_sigma;
  // Clean: enough ranges, rarely hinted, not found biased, and no rack in the way, or a rack whose
  // ranges stay as tight as the radio's (its direct path gets through the goods, delayed by
  // centimetres, not a reflection's decimetres): such a link is tested like a line-of-sight one,
  // and the residual test below drops it if its delay shows.
  const auto usable = [](const Link& l) { return l.n >= 3; };
  const double tight = options_.tight_spread * options_.range_sigma;
  const auto clean = [&](const Link& l) {
    if (!usable(l) || l.biased || l.hints > options_.hint_share * static_cast<double>(l.n)) {
      return false;
    }
    return !l.blocked || (l.n >= options_.tight_min_n && l.Spread(floor) <= tight);
  };
  int n_clean = 0, n_usable = 0;
  double zmax = 1e300;
  for (const Link& l : links_) {
    if (clean(l)) ++n_clean;
    if (usable(l)) {
      ++n_usable;
      zmax = std::min(zmax, l.anchor.z() - 0.2);
    }
  }
  const bool want_z = !options_.height && options_.solve_height;
  const int need2 = 3;
  bool clean_only = n_clean >= need2;
  // A weak prior on z (start_height +- z_prior_sigma) keeps a solve whose links cannot tell z from
  // y (anchors on the ceiling in one line) from running off along that direction.
  const double w_z = 1.0 / (options_.z_prior_sigma * options_.z_prior_sigma);
  for (int drop = 0; drop < 6; ++drop) {
    // z as well where the links allow (three clean ones determine x, y, z; without clean ones,
    // four of any kind): with anchors on the ceiling a wrong z biases x, y by as much.
    const bool three_d = want_z && (clean_only ? n_clean >= 3 : n_usable >= 4);
    const int dim = three_d ? 3 : 2;
    Vec3 p = pos_;
    if (options_.height) p.z() = *options_.height;
    Eigen::Matrix3d h = Eigen::Matrix3d::Zero();
    int used = 0;
    for (int it = 0; it < 6; ++it) {
      h.setZero();
      Vec3 g = Vec3::Zero();
      used = 0;
      for (const Link& l : links_) {
        if (!usable(l) || (clean_only && !clean(l))) continue;
        const bool suspect = !clean(l);
        const double s = l.Spread(floor);
        const double w = suspect ? 1.0 / (options_.nlos_sigma * options_.nlos_sigma)
                                 : static_cast<double>(l.n) / (s * s);
        const Vec3 d = p - l.anchor;
        const double dist = d.norm();
        if (!(dist > 1e-6)) continue;
        Vec3 j = d / dist;
        if (!three_d) j.z() = 0.0;
        const double e = l.mean - dist;
        h += w * j * j.transpose();
        g += w * j * e;
        ++used;
      }
      if (three_d) {
        h(2, 2) += w_z;
        g(2) += w_z * (options_.start_height - p.z());
      }
      if (used < dim) break;
      Vec3 step = Vec3::Zero();
      if (three_d) {
        Eigen::LDLT<Eigen::Matrix3d> ldlt(h);
        if (ldlt.info() != Eigen::Success) break;
        step = ldlt.solve(g);
      } else {
        const Mat2 h2 = h.topLeftCorner<2, 2>();
        if (!(h2.determinant() > 1e-12 * h2.trace() * h2.trace())) break;
        step.head<2>() = h2.inverse() * g.head<2>();
      }
      if (!step.allFinite() || step.norm() > 20.0) break;
      p += step;
      if (three_d) p.z() = Clamp(p.z(), 0.0, zmax);
      if (step.norm() < 1e-5) break;
    }
    if (used < dim) return;  // too little to solve: keep the previous estimate
    Mat3 cov = Mat3::Zero();
    if (three_d) {
      const Mat3 inv = h.inverse();
      if (!inv.allFinite()) return;
      cov = inv;
    } else {
      const Mat2 h2 = h.topLeftCorner<2, 2>();
      if (!(h2.determinant() > 0.0)) return;
      cov.topLeftCorner<2, 2>() = h2.inverse();
    }
    // Clean links in a degenerate geometry (e.g. all in one line): the suspects' information
    // (at nlos_sigma) is worth more than their bias.
    const double horizontal = std::sqrt(0.5 * (cov(0, 0) + cov(1, 1)));
    if (clean_only && n_usable > n_clean && dwell_epochs_ >= 10 &&
        horizontal > options_.degenerate_sigma) {
      clean_only = false;
      continue;
    }
    pos_ = p;
    cov_ = cov;
    if (three_d) have_z_ = true;
    kept_ = clean_only ? used : 0;
    if (!clean_only || used <= dim + 1 || dwell_epochs_ < 10) return;
    // Biased links: the largest positive mean residual against the fit, if far beyond its
    // standard error (NLOS only ever lengthens a range), is dropped and the rest re-solved.
    Link* worst = nullptr;
    double worst_e = 0.0;
    for (Link& l : links_) {
      if (!clean(l)) continue;
      const double s = l.Spread(floor);
      const double e = l.mean - (pos_ - l.anchor).norm();
      const double se = std::sqrt(s * s / l.n + options_.bias_floor * options_.bias_floor);
      if (e > options_.bias_min && e > options_.bias_z * se && e > worst_e) {
        worst = &l;
        worst_e = e;
      }
    }
    if (worst == nullptr) return;
    worst->biased = true;
    --n_clean;
  }
}

void ItemEstimator::UpdatePlace() {
  if (site_ == nullptr) return;
  if ((pos_ - place_at_).norm() < 0.02) return;
  place_at_ = pos_;
  const ShelfProximity near = NearestShelf(*site_, pos_.head<2>());
  const bool on = near.shelf != nullptr && near.distance <= options_.shelf_max_distance;
  shelf_ = on ? near.shelf->id : std::string();
  level_ = on ? ShelfLevel(*near.shelf, options_.height ? *options_.height : pos_.z(),
                           options_.level_tolerance)
              : std::nullopt;
  const Zone* z = ZoneAt(*site_, pos_.head<2>());
  zone_ = z ? z->id : std::string();
}

}  // namespace rtls::core
