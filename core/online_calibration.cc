#include "core/online_calibration.h"

#include <algorithm>
#include <cmath>

namespace rtls::core {

bool OnlineCalibrationOptions::Valid(std::string* why) const {
  const auto bad = [why](const char* what) {
    if (why != nullptr) *why = what;
    return false;
  };
  if (!(time_constant_s > 0.0) || !std::isfinite(time_constant_s)) {
    return bad("time_constant_s: expected a finite number > 0 s");
  }
  if (min_samples < 1) return bad("min_samples: expected >= 1");
  if (!(gate_m > 0.0)) return bad("gate_m: expected > 0 m");
  if (!(history_interval_s > 0.0) || !std::isfinite(history_interval_s)) {
    return bad("history_interval_s: expected a finite number > 0 s");
  }
  if (history_len < 0) return bad("history_len: expected >= 0");
  return true;
}

OnlineCalibration::OnlineCalibration(std::size_t anchors, OnlineCalibrationOptions options)
    : options_(options), anchors_(anchors) {}

double OnlineCalibration::Sigma(const PerAnchor& a) const {
  if (a.samples < 2 || a.weight <= 1.0) return 0.0;
  // The weighted variance over the effective sample count (the weights' sum: exact for equal
  // weights, a little high with forgetting).
  return std::sqrt(std::max(0.0, a.m2 / a.weight) / a.weight);
}

void OnlineCalibration::Observe(int anchor, double e, double t) {
  if (anchor < 0 || static_cast<std::size_t>(anchor) >= anchors_.size()) return;
  if (!std::isfinite(e) || !std::isfinite(t)) return;
  PerAnchor& a = anchors_[static_cast<std::size_t>(anchor)];
  if (a.samples >= options_.min_samples && std::abs(e - a.mean) > options_.gate_m) {
    ++a.gated;
    return;
  }
  // West's weighted incremental mean and variance, every older weight scaled by the forgetting.
  const double dt = a.last_t < 0.0 ? 0.0 : std::max(0.0, t - a.last_t);
  const double keep = std::exp(-dt / options_.time_constant_s);
  a.weight = keep * a.weight + 1.0;
  a.m2 *= keep;
  const double delta = e - a.mean;
  a.mean += delta / a.weight;
  a.m2 += delta * (e - a.mean);
  ++a.samples;
  a.last_t = std::max(a.last_t, t);
  if (options_.history_len > 0 && t >= a.next_history_t) {
    a.history.push_back({t, a.mean, Sigma(a), a.samples});
    while (a.history.size() > static_cast<std::size_t>(options_.history_len)) {
      a.history.pop_front();
    }
    a.next_history_t = t + options_.history_interval_s;
  }
}

double OnlineCalibration::Correction(int anchor) const {
  if (!options_.apply || anchor < 0 || static_cast<std::size_t>(anchor) >= anchors_.size()) {
    return 0.0;
  }
  const PerAnchor& a = anchors_[static_cast<std::size_t>(anchor)];
  return a.samples >= options_.min_samples ? a.mean : 0.0;
}

bool OnlineCalibration::Applied(int anchor) const {
  return options_.apply && anchor >= 0 && static_cast<std::size_t>(anchor) < anchors_.size() &&
         anchors_[static_cast<std::size_t>(anchor)].samples >= options_.min_samples;
}

AnchorBiasEstimate OnlineCalibration::Estimate(int anchor) const {
  AnchorBiasEstimate out;
  if (anchor < 0 || static_cast<std::size_t>(anchor) >= anchors_.size()) return out;
  const PerAnchor& a = anchors_[static_cast<std::size_t>(anchor)];
  out.bias = a.mean;
  out.sigma = Sigma(a);
  out.samples = a.samples;
  out.gated = a.gated;
  out.last_t = a.last_t;
  out.applied = options_.apply && a.samples >= options_.min_samples;
  out.history.assign(a.history.begin(), a.history.end());
  return out;
}

void OnlineCalibration::CarryFrom(const OnlineCalibration& other, int from, int to) {
  if (from < 0 || static_cast<std::size_t>(from) >= other.anchors_.size() || to < 0 ||
      static_cast<std::size_t>(to) >= anchors_.size()) {
    return;
  }
  anchors_[static_cast<std::size_t>(to)] = other.anchors_[static_cast<std::size_t>(from)];
}

AnchorCalibrationState OnlineCalibration::State(int anchor) const {
  AnchorCalibrationState out;
  if (anchor < 0 || static_cast<std::size_t>(anchor) >= anchors_.size()) return out;
  const PerAnchor& a = anchors_[static_cast<std::size_t>(anchor)];
  out.weight = a.weight;
  out.mean = a.mean;
  out.m2 = a.m2;
  out.samples = a.samples;
  out.gated = a.gated;
  out.last_t = a.last_t;
  out.next_history_t = a.next_history_t;
  out.history.assign(a.history.begin(), a.history.end());
  return out;
}

bool OnlineCalibration::Restore(int anchor, const AnchorCalibrationState& s) {
  if (anchor < 0 || static_cast<std::size_t>(anchor) >= anchors_.size()) return false;
  const auto finite = [](double v) { return std::isfinite(v); };
  if (!finite(s.weight) || !finite(s.mean) || !finite(s.m2) || !finite(s.last_t) ||
      !finite(s.next_history_t) || s.weight < 0.0 || s.m2 < 0.0 || s.samples < 0 || s.gated < 0) {
    return false;
  }
  for (std::size_t i = 0; i < s.history.size(); ++i) {
    const CalibrationPoint& p = s.history[i];
    if (!finite(p.t) || !finite(p.bias) || !finite(p.sigma) || p.samples < 0) return false;
    if (i > 0 && p.t < s.history[i - 1].t) return false;
  }
  PerAnchor& a = anchors_[static_cast<std::size_t>(anchor)];
  a.weight = s.weight;
  a.mean = s.mean;
  a.m2 = s.m2;
  a.samples = s.samples;
  a.gated = s.gated;
  a.last_t = s.last_t;
  a.next_history_t = s.next_history_t;
  a.history.assign(s.history.begin(), s.history.end());
  while (options_.history_len >= 0 &&
         a.history.size() > static_cast<std::size_t>(options_.history_len)) {
    a.history.pop_front();
  }
  return true;
}

}  // namespace rtls::core
