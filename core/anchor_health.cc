#include "core/anchor_health.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <utility>
#include <variant>

namespace rtls::core {
namespace {

constexpr double kSlowBucketS = 10.0;
constexpr double kClearFraction = 0.7;  // a suspect anchor is ok again below 70 % of a threshold

const Fix* FixOf(const std::string& tag, const Fix* fixes, std::size_t n) {
  const Fix* found = nullptr;
  for (std::size_t i = 0; i < n; ++i) {
    if (fixes[i].tag == tag) found = &fixes[i];
  }
  return found;
}

bool Contains(const std::vector<std::string>& ids, const std::string& id) {
  return std::find(ids.begin(), ids.end(), id) != ids.end();
}

std::string Fmt(const char* format, double a, double b) {
  char buf[160];
  std::snprintf(buf, sizeof buf, format, a, b);
  return buf;
}

}  // namespace

const char* AnchorStateName(AnchorState state) {
  switch (state) {
    case AnchorState::kOk:
      return "ok";
    case AnchorState::kSilent:
      return "silent";
    case AnchorState::kSuspect:
      return "suspect";
  }
  return "ok";
}

bool AnchorHealthOptions::Valid(std::string* why) const {
  const auto bad = [why](const char* what) {
    if (why != nullptr) *why = what;
    return false;
  };
  if (!(window_s >= 1.0) || !std::isfinite(window_s)) return bad("window_s: expected >= 1 s");
  if (!(silent_after_s > 0.0)) return bad("silent_after_s: expected > 0 s");
  if (!(suspect_rejected_share > 0.0 && suspect_rejected_share <= 1.0)) {
    return bad("suspect_rejected_share: expected a share in (0, 1]");
  }
  if (min_fixes < 1) return bad("min_fixes: expected >= 1");
  if (!(bias_threshold > 0.0)) return bad("bias_threshold: expected > 0 m");
  if (min_bias_samples < 1) return bad("min_bias_samples: expected >= 1");
  if (!(residual_threshold > 0.0)) return bad("residual_threshold: expected > 0 m");
  if (min_residuals < 1) return bad("min_residuals: expected >= 1");
  if (!(drift_window_s >= window_s) || !std::isfinite(drift_window_s)) {
    return bad("drift_window_s: expected >= window_s");
  }
  return true;
}

AnchorHealth::AnchorHealth(const Site& site, AnchorHealthOptions options)
    : site_(site), options_(options), anchors_(site.anchors.size()) {
  for (std::size_t j = 0; j < site.anchors.size(); ++j)
    index_[site.anchors[j].id] = static_cast<int>(j);
  for (const TagInfo& t : site.tags) {
    if (t.kind == TagKind::kReference && t.pos) references_[t.id] = *t.pos;
  }
}

void AnchorHealth::Rebase(const Site& site) {
  std::vector<PerAnchor> next(site.anchors.size());
  for (std::size_t j = 0; j < site.anchors.size(); ++j) {
    const Anchor& a = site.anchors[j];
    const int old = site_.AnchorIndex(a.id);
    if (old < 0) continue;
    PerAnchor& carried = anchors_[static_cast<std::size_t>(old)];
    const Anchor& was = site_.anchors[static_cast<std::size_t>(old)];
    if (was.pos == a.pos && was.bias == a.bias) {
      next[j] = std::move(carried);
    } else {
      next[j].last_heard = carried.last_heard;  // its residuals and biases were of the old place
    }
  }
  anchors_ = std::move(next);
  site_ = site;
  index_.clear();
  for (std::size_t j = 0; j < site.anchors.size(); ++j) {
    index_[site.anchors[j].id] = static_cast<int>(j);
  }
  references_.clear();
  for (const TagInfo& t : site.tags) {
    if (t.kind == TagKind::kReference && t.pos) references_[t.id] = *t.pos;
  }
}

AnchorHealth::Bucket& AnchorHealth::At(std::deque<Bucket>* buckets, double width, double now) {
  const auto slot = static_cast<std::int64_t>(std::floor(now / width));
  if (buckets->empty() || buckets->back().slot < slot) {
    Bucket b;
    b.slot = slot;
    buckets->push_back(b);
    return buckets->back();
  }
  // Out of order (an older `now`): the newest bucket at or before it, else the oldest.
  for (auto it = buckets->rbegin(); it != buckets->rend(); ++it) {
    if (it->slot <= slot) return *it;
  }
  return buckets->front();
}

void AnchorHealth::Heard(int anchor, double now) {
  if (anchor < 0 || static_cast<std::size_t>(anchor) >= anchors_.size()) return;
  if (start_ < 0.0) start_ = now;
  PerAnchor& a = anchors_[static_cast<std::size_t>(anchor)];
  a.last_heard = std::max(a.last_heard, now);
  ++At(&a.recent, 1.0, now).heard;
}

void AnchorHealth::InFix(int anchor, bool rejected, const double* residual, double now) {
  if (anchor < 0 || static_cast<std::size_t>(anchor) >= anchors_.size()) return;
  PerAnchor& a = anchors_[static_cast<std::size_t>(anchor)];
  Bucket& b = At(&a.recent, 1.0, now);
  ++b.fixes;
  if (rejected) ++b.rejected;
  if (residual != nullptr && std::isfinite(*residual)) {
    ++b.residuals;
    b.residual_sum += *residual;
    Bucket& s = At(&a.slow, kSlowBucketS, now);
    ++s.residuals;
    s.residual_sum += *residual;
  }
}

void AnchorHealth::ReferenceBias(int anchor, double bias, double now, double correction) {
  if (anchor < 0 || static_cast<std::size_t>(anchor) >= anchors_.size() || !std::isfinite(bias) ||
      !std::isfinite(correction))
    return;
  PerAnchor& a = anchors_[static_cast<std::size_t>(anchor)];
  Bucket& b = At(&a.recent, 1.0, now);
  ++b.biases;
  b.bias_sum += bias - correction;
  b.raw_bias_sum += bias;
  Bucket& s = At(&a.slow, kSlowBucketS, now);
  ++s.biases;
  s.raw_bias_sum += bias;
}

void AnchorHealth::Calibrated(int anchor, bool calibrated) {
  if (anchor < 0 || static_cast<std::size_t>(anchor) >= anchors_.size()) return;
  anchors_[static_cast<std::size_t>(anchor)].calibrated = calibrated;
}

void AnchorHealth::Observe(const Measurement& m, const Fix* fixes, std::size_t n_fixes, double now,
                           const OnlineCalibration* calibration) {
  if (start_ < 0.0) start_ = now;
  if (calibration != nullptr && calibration->anchors() != anchors_.size()) calibration = nullptr;
  const auto index_of = [this](const std::string& id) {
    const auto it = index_.find(id);
    return it == index_.end() ? -1 : it->second;
  };
  if (const auto* e = std::get_if<RangeEpoch>(&m)) {
    const Fix* fix = FixOf(e->tag, fixes, n_fixes);
    const auto ref = references_.find(e->tag);  // a map: Site::FindTag is a linear search
    const bool reference = ref != references_.end();
    for (const Range& r : e->ranges) {
      const int j = index_of(r.anchor);
      if (j < 0) continue;
      Heard(j, now);
      const Anchor& a = site_.anchors[static_cast<std::size_t>(j)];
      // What the engine subtracted from this range before the solve (0 when not applied).
      const bool calibrated = calibration != nullptr && calibration->Applied(j);
      const double correction = calibrated ? calibration->Correction(j) : 0.0;
      Calibrated(j, calibrated);
      if (reference) {
        ReferenceBias(j, r.d - a.bias - (ref->second - a.pos).norm(), now, correction);
      }
      if (fix == nullptr) continue;
      const bool rejected = Contains(fix->rejected, r.anchor);
      const double residual = r.d - a.bias - correction - (fix->pos - a.pos).norm();
      InFix(j, rejected, rejected ? nullptr : &residual, now);
    }
  } else if (const auto* x = std::get_if<TwrExchange>(&m)) {
    Heard(index_of(x->anchor), now);
  } else if (const auto* b = std::get_if<TdoaBlink>(&m)) {
    const Fix* fix = FixOf(b->tag, fixes, n_fixes);
    std::vector<int> seen;
    for (const TdoaArrival& arr : b->arrivals) seen.push_back(index_of(arr.anchor));
    for (const TdoaPair& p : b->pairs) {
      seen.push_back(index_of(p.a));
      seen.push_back(index_of(p.b));
    }
    std::sort(seen.begin(), seen.end());
    seen.erase(std::unique(seen.begin(), seen.end()), seen.end());
    for (int j : seen) {
      if (j < 0) continue;
      Heard(j, now);
      if (fix != nullptr) {
        InFix(j, Contains(fix->rejected, site_.anchors[static_cast<std::size_t>(j)].id), nullptr,
              now);
      }
    }
  }
}

void AnchorHealth::Prune(PerAnchor* a, double now) {
  const auto recent_min = static_cast<std::int64_t>(std::floor((now - options_.window_s) / 1.0));
  while (!a->recent.empty() && a->recent.front().slot <= recent_min) a->recent.pop_front();
  const auto slow_min =
      static_cast<std::int64_t>(std::floor((now - options_.drift_window_s) / kSlowBucketS));
  while (!a->slow.empty() && a->slow.front().slot <= slow_min) a->slow.pop_front();
}

std::vector<AnchorHealthReport> AnchorHealth::Evaluate(double now,
                                                       std::vector<AnchorHealthEvent>* events) {
  if (start_ < 0.0) start_ = now;
  std::vector<AnchorHealthReport> out;
  out.reserve(anchors_.size());
  const double span = std::clamp(now - start_, 1.0, options_.window_s);
  for (std::size_t j = 0; j < anchors_.size(); ++j) {
    PerAnchor& a = anchors_[j];
    Prune(&a, now);
    AnchorHealthReport r;
    r.id = site_.anchors[j].id;
    r.last_heard = a.last_heard;
    int heard = 0, residuals = 0;
    double residual_sum = 0.0, bias_sum = 0.0, raw_bias_sum = 0.0;
    for (const Bucket& b : a.recent) {
      heard += b.heard;
      r.fixes += b.fixes;
      residuals += b.residuals;
      residual_sum += b.residual_sum;
      r.bias_samples += b.biases;
      bias_sum += b.bias_sum;
      raw_bias_sum += b.raw_bias_sum;
    }
    r.calibrated = a.calibrated;
    int rejected = 0;
    for (const Bucket& b : a.recent) rejected += b.rejected;
    r.reports_per_s = heard / span;
    r.rejected_share = r.fixes > 0 ? static_cast<double>(rejected) / r.fixes : 0.0;
    r.residual_mean = residuals > 0 ? residual_sum / residuals : 0.0;
    r.bias = r.bias_samples > 0 ? bias_sum / r.bias_samples : 0.0;
    r.bias_raw = r.bias_samples > 0 ? raw_bias_sum / r.bias_samples : 0.0;
    int slow_n = 0, early_n = 0;
    double slow_sum = 0.0, early_sum = 0.0;
    const std::int64_t early_end =
        a.slow.empty() ? 0
                       : a.slow.front().slot +
                             static_cast<std::int64_t>(std::ceil(options_.window_s / kSlowBucketS));
    for (const Bucket& b : a.slow) {
      slow_n += b.residuals;
      slow_sum += b.residual_sum;
      // The raw bias over the drift window's first window_s (or since the anchor was first seen).
      if (b.slot < early_end) {
        early_n += b.biases;
        early_sum += b.raw_bias_sum;
      }
    }
    r.residual_drift = residuals > 0 && slow_n > 0 ? r.residual_mean - slow_sum / slow_n : 0.0;
    // Only once the window has moved past the early span, so that it compares two spans.
    const bool drift_known = r.bias_samples >= options_.min_bias_samples &&
                             early_n >= options_.min_bias_samples && !a.slow.empty() &&
                             now - static_cast<double>(early_end) * kSlowBucketS >= 0.0;
    r.bias_drift = drift_known ? r.bias_raw - early_sum / early_n : 0.0;

    // Thresholds: entering suspect at the threshold, leaving below kClearFraction of it.
    const bool was_suspect = a.state == AnchorState::kSuspect;
    const double k = was_suspect ? kClearFraction : 1.0;
    const double since = a.last_heard >= 0.0 ? a.last_heard : start_;
    if (now - since > options_.silent_after_s) {
      r.state = AnchorState::kSilent;
      r.reason = a.last_heard >= 0.0 ? Fmt("no range for %.0f s (silent_after_s %g)", now - since,
                                           options_.silent_after_s)
                                     : Fmt("never heard in %.0f s (silent_after_s %g)", now - since,
                                           options_.silent_after_s);
    } else if (r.fixes >= options_.min_fixes &&
               r.rejected_share > k * options_.suspect_rejected_share) {
      r.state = AnchorState::kSuspect;
      r.reason = Fmt("rejected in %.0f %% of its fixes (suspect_rejected_share %g)",
                     100.0 * r.rejected_share, options_.suspect_rejected_share);
    } else if (r.bias_samples >= options_.min_bias_samples &&
               std::abs(r.bias) > k * options_.bias_threshold) {
      r.state = AnchorState::kSuspect;
      r.reason =
          Fmt(r.calibrated ? "reference tags see a range bias of %.3f m after calibration "
                             "(bias_threshold %g m)"
                           : "reference tags see a range bias of %.3f m (bias_threshold %g m)",
              r.bias, options_.bias_threshold);
    } else if (drift_known && std::abs(r.bias_drift) > k * options_.bias_threshold) {
      r.state = AnchorState::kSuspect;
      r.reason = Fmt("its range bias moved by %.3f m in the drift window (bias_threshold %g m)",
                     r.bias_drift, options_.bias_threshold);
    } else if (r.bias_samples < options_.min_bias_samples && residuals >= options_.min_residuals &&
               std::abs(r.residual_mean) > k * options_.residual_threshold) {
      r.state = AnchorState::kSuspect;
      r.reason = Fmt("mean range residual %.3f m (residual_threshold %g m)", r.residual_mean,
                     options_.residual_threshold);
    }
    if (r.state != a.state) {
      a.state = r.state;
      if (events != nullptr) events->push_back({r.id, r.state, r.reason, now});
    }
    out.push_back(std::move(r));
  }
  return out;
}

}  // namespace rtls::core
