// One robust estimator for the TOA and TDOA solvers: which observations of an epoch to keep.
//
// The solvers supply a model (below); this file owns the rule that decides, and the search:
// - Evidence first: the all-observation fit is kept when it is consistent; subsets are searched
// only
//   when it is not, so in line of sight the robust path costs one test and rejects (almost)
//   nothing.
// - Consistent (one rule for every fit): chi^2 of the used observations (whitened, at the a-priori
//   sigmas) within its 1 - false_alarm quantile, every used observation's standardised residual
//   |r_i| / (sigma_i sqrt(1 - h_ii)) (h_ii its leverage) within the gate, and every dropped one an
//   outlier of the fit: beyond the gate, and for delay-only models (TOA ranges, TDOA arrivals: NLOS
//   only lengthens a path) late by more than it (the NLOS sign test). So a subset is only chosen
//   on evidence: a chance failure of the all-observation test in line of sight, where no single
//   observation stands out, keeps all of them. The gate is max(outlier_sigma, the two-sided
//   Bonferroni quantile z(1 - false_alarm / (2 used))), so the per-observation test does not raise
//   the false-alarm rate as epochs grow.
// - kEnumerate drops 1, 2, ... observations and stops at the first count with a consistent subset
//   (least chi^2 of that count). Each subset's cheap start is screened first (its standardised cost
//   within 4 q + 16 and residuals within 2 gate + 2: an outlier-free subset starts within noise of
//   its optimum) and only the starts that pass are refined. kRansac draws model.kSample
//   observations (SplitMix64 seeded by SolverOptions.seed and n), keeps the largest consensus
//   (ties: least chi^2), stops once a clean draw is 99 % likely (at least kRansacMinIterations, at
//   most kRansacMaxIterations), then refits on the consensus until it settles. kAuto enumerates
//   while the subsets to try number at most kAutoEnumerateBudget, else RANSAC.
// - With no consistent subset, the subset of least Score (chi^2 + gate^2 per dropped observation)
//   seen (the best start among the screened-out ones, refined) is returned, flagged `consistent =
//   false`, when what it drops is outlying (DropsAreOutliers).
// - The caller keeps a returned subset (consistent or not) only if its Score beats the
//   all-observation fit's: a drop must remove more than gate^2 of chi^2.
//
// A model M provides (all const, no allocation):
//   using Fit;                                    // a fitted (or started) hypothesis
//   static constexpr int kUnknowns, kSample;      // parameters; RANSAC's sample size
//   static constexpr bool kDelayOnly;             // NLOS can only make an observation late
//   static constexpr double kSampleSlack;         // RANSAC's consensus gate factor (noisy samples)
//   static constexpr bool kLeverageGate;          // kept residuals gated as r_i / (sigma_i sqrt(1
//   - h_ii))
//                                                 // (true) or as raw r_i / sigma_i (false)
//   int size();
//   bool Start(Mask used, Fit*);                  // cheap start on `used` (false: cannot)
//   bool Hypothesis(Mask sample, Fit*);           // RANSAC's fit of a sample
//   bool Refine(Mask used, bool search, Fit*);    // iterate from the Fit's point (search: coarse)
//   bool Spans(Mask used);                        // the used anchors determine the unknowns
//   double Normalised(int i, const Fit&);         // r_i / sigma_i, for any i
//   double Chi2(Mask used, const Fit&);           // whitened cost of the used observations
//   double Leverage(int i, Mask used, const Fit&);// h_ii of a used observation, in [0, 1]
#pragma once

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <limits>

#include "core/random.h"
#include "core/solution.h"

namespace rtls::core::robust {

using Mask = std::uint32_t;

inline constexpr double kInf = std::numeric_limits<double>::infinity();
inline constexpr long kAutoEnumerateBudget = 256;  // subsets kAuto enumerates before RANSAC
inline constexpr long kEnumerateBudget = 4096;     // kEnumerate's own hard cap
inline constexpr int kRansacMaxIterations = 200;
inline constexpr int kRansacMinIterations = 32;

inline int Bits(Mask m) { return __builtin_popcount(m); }
inline Mask AllMask(int n) { return n >= 32 ? ~Mask{0} : ((Mask{1} << n) - 1); }
inline bool Has(Mask m, int i) { return ((m >> i) & 1u) != 0; }

// C(n, k) saturated at 2^40 (only compared with budgets).
long Choose(int n, int k);
// Standard normal quantile (Acklam's rational approximation, relative error below 1.2e-9).
double NormalQuantile(double p);
// Chi-square quantile by Wilson-Hilferty (within 1 % for dof >= 1 at p >= 0.9); 0 for dof <= 0.
double ChiSquareQuantile(int dof, double p);
// The per-observation gate of a fit with `used` observations (see the header).
double ResidualGate(const SolverOptions& o, int used);
// The chi^2 1 - false_alarm quantile with `dof` degrees of freedom (the consistency test).
double ConsistencyQuantile(const SolverOptions& o, int dof);
// The chi^2 99 % quantile (the start screen).
double ChiSquare99(int dof);
// ResidualGate, ConsistencyQuantile and ChiSquare99 are looked up in a per-thread table for
// 0..kMaxAnchorsPerEpoch observations, rebuilt only when false_alarm or outlier_sigma change, so
// the consistency test costs no quantile evaluation per call.
// IRLS weight of a normalised residual u = r / sigma under the options' loss (1 for kNone).
double LossWeight(const SolverOptions& o, double u);
// Most observations the search may drop: max_rejected, and at least min_keep kept.
int MaxDrop(int n, int min_keep, const SolverOptions& o);

// What a subset costs: its chi^2 plus gate^2 per dropped observation, so that a drop pays only
// where it removes more than a gate's worth of chi^2 (the evidence rule, for the fallback and for
// comparing a fallback with the all-observation fit).
template <class M>
double Score(const M& m, Mask used, const typename M::Fit& f, const SolverOptions& o) {
  const double gate = ResidualGate(o, m.size());
  return m.Chi2(used, f) + gate * gate * (m.size() - Bits(used));
}

template <class M>
struct Choice {
  Mask used = 0;
  typename M::Fit fit;
  bool consistent = false;
  bool found = false;  // false: nothing fitted at all (the caller keeps its full fit)
};

// The one consistency rule. `chi2` (optional) gets the used observations' chi^2.
template <class M>
bool Consistent(const M& m, Mask used, const typename M::Fit& f, const SolverOptions& o,
                double* chi2 = nullptr) {
  const int n = m.size();
  const int k = Bits(used);
  const double c2 = m.Chi2(used, f);
  if (chi2 != nullptr) *chi2 = c2;
  if (!(c2 <= ConsistencyQuantile(o, k - M::kUnknowns))) return false;
  const double gate = ResidualGate(o, k);
  for (int i = 0; i < n; ++i) {
    const double u = m.Normalised(i, f);
    if (Has(used, i)) {
      const double shrink =
          M::kLeverageGate ? std::sqrt(std::max(1.0 - m.Leverage(i, used, f), 1e-2)) : 1.0;
      if (!(std::abs(u) <= gate * shrink)) return false;
    } else if (M::kDelayOnly ? !(u > gate) : !(std::abs(u) > gate)) {
      return false;  // reject only on evidence: a dropped observation is an outlier of this fit
    }
  }
  return true;
}

// Every dropped observation is an outlier of the fit on `used` (late by more than the gate for
// delay-only models, beyond it either way otherwise): the evidence a rejection needs.
template <class M>
bool DropsAreOutliers(const M& m, Mask used, const typename M::Fit& f, const SolverOptions& o) {
  const double gate = ResidualGate(o, Bits(used));
  for (int i = 0; i < m.size(); ++i) {
    if (Has(used, i)) continue;
    const double u = m.Normalised(i, f);
    if (M::kDelayOnly ? !(u > gate) : !(std::abs(u) > gate)) return false;
  }
  return true;
}

// A start worth refining (see the header); `cost` gets its standardised cost.
template <class M>
bool WorthRefining(const M& m, Mask used, const typename M::Fit& start, const SolverOptions& o,
                   double* cost) {
  const int k = Bits(used);
  const double gate = ResidualGate(o, k);
  const double z_limit = 2.0 * gate + 2.0;
  bool ok = true;
  for (int i = 0; i < m.size(); ++i) {
    const double u = m.Normalised(i, start);
    if (!Has(used, i)) {
      if (M::kDelayOnly && u < -z_limit) ok = false;
    } else if (std::abs(u) > z_limit) {
      ok = false;
    }
  }
  *cost = m.Chi2(used, start);
  return ok && *cost <= 4.0 * ChiSquare99(k - M::kUnknowns) + 16.0;
}

// Enumeration of subsets (see the header), level by level while the subsets tried stay within
// `budget`. Returns false when the budget stopped it before k_max with nothing consistent.
template <class M>
bool Enumerate(const M& m, const SolverOptions& o, int k_max, long budget, Choice<M>* out) {
  const int n = m.size();
  long total = 0;
  bool complete = true;
  const Mask all = AllMask(n);
  // Two fallbacks: the refined fit of least Score whose drops are outliers of it, and the
  // screened-out start of least Score (refined and checked the same way at the end).
  double fallback_score = kInf;
  Mask fallback = 0;
  typename M::Fit fallback_fit;
  double start_score = kInf;
  Mask start_fallback = 0;
  typename M::Fit fallback_start;
  for (int k = 1; k <= k_max; ++k) {
    total += Choose(n, k);
    if (total > budget) {
      complete = false;
      break;
    }
    const double penalty = [&] {
      const double g = ResidualGate(o, n);
      return g * g * k;
    }();
    double best_chi2 = kInf;
    // Gosper's hack: every n-bit mask with k bits set (the dropped ones).
    const std::uint64_t limit = 1ull << n;
    for (std::uint64_t drop = (1ull << k) - 1; drop < limit;) {
      const Mask used = all & ~static_cast<Mask>(drop);
      typename M::Fit f;
      double start_cost = kInf;
      if (m.Start(used, &f) && m.Spans(used)) {
        if (WorthRefining(m, used, f, o, &start_cost) && m.Refine(used, true, &f)) {
          double c2 = kInf;
          if (Consistent(m, used, f, o, &c2)) {
            if (c2 < best_chi2) {
              best_chi2 = c2;
              out->used = used;
              out->fit = f;
              out->consistent = out->found = true;
            }
          } else if (c2 + penalty < fallback_score && DropsAreOutliers(m, used, f, o)) {
            fallback_score = c2 + penalty;
            fallback = used;
            fallback_fit = f;
          }
        } else if (start_cost + penalty < start_score) {
          start_score = start_cost + penalty;
          start_fallback = used;
          fallback_start = f;
        }
      }
      const std::uint64_t c = drop & (~drop + 1);
      const std::uint64_t r = drop + c;
      drop = (((r ^ drop) >> 2) / c) | r;
    }
    if (out->consistent) return true;
  }
  if (start_fallback != 0 && start_score < fallback_score &&
      m.Refine(start_fallback, true, &fallback_start) &&
      DropsAreOutliers(m, start_fallback, fallback_start, o) &&
      Score(m, start_fallback, fallback_start, o) < fallback_score) {
    fallback = start_fallback;
    fallback_fit = fallback_start;
  }
  if (fallback != 0) {
    out->used = fallback;
    out->fit = fallback_fit;
    out->consistent = Consistent(m, fallback, fallback_fit, o);
    out->found = true;
  }
  return complete;
}

// RANSAC (see the header). Returns false without a consensus of at least `min_keep`.
template <class M>
bool Ransac(const M& m, const SolverOptions& o, int min_keep, Choice<M>* out) {
  const int n = m.size();
  const int s = M::kSample;
  if (n <= s) return false;
  SplitMix64 rng(o.seed ^ (0xD1B54A32D192ED03ull * static_cast<std::uint64_t>(n)));
  int idx[kMaxAnchorsPerEpoch];
  Mask best_mask = 0;
  int best_count = 0;
  double best_chi2 = kInf;
  const double gate = M::kSampleSlack * ResidualGate(o, n);
  int iterations = kRansacMaxIterations;
  for (int it = 0; it < iterations; ++it) {
    for (int i = 0; i < n; ++i) idx[i] = i;
    Mask sample = 0;
    for (int k = 0; k < s; ++k) {  // partial Fisher-Yates
      const int j = k + rng.Below(n - k);
      std::swap(idx[k], idx[j]);
      sample |= Mask{1} << idx[k];
    }
    typename M::Fit f;
    if (!m.Spans(sample) || !m.Hypothesis(sample, &f)) continue;
    Mask inliers = 0;
    double chi2 = 0.0;
    bool early = false;
    for (int i = 0; i < n; ++i) {
      const double u = m.Normalised(i, f);
      if (std::abs(u) <= gate) {
        inliers |= Mask{1} << i;
        chi2 += u * u;
      } else if (M::kDelayOnly && u < -gate) {
        early = true;  // an observation before the hypothesis allows: the sample holds a late one
      }
    }
    if (early) continue;
    const int count = Bits(inliers);
    if (count > best_count || (count == best_count && chi2 < best_chi2)) {
      best_count = count;
      best_chi2 = chi2;
      best_mask = inliers;
      // Enough draws for a 99 % chance of one all-inlier sample (without replacement).
      const double p_good =
          static_cast<double>(Choose(count, s)) / static_cast<double>(Choose(n, s));
      if (p_good >= 1.0 - 1e-12) {
        iterations = std::min(iterations, std::max(kRansacMinIterations, it + 1));
      } else if (p_good > 0.0) {
        const double need = std::min(std::log(0.01) / std::log(1.0 - p_good),
                                     static_cast<double>(kRansacMaxIterations));
        iterations = std::max(kRansacMinIterations, static_cast<int>(std::ceil(need)));
      }
    }
  }
  if (best_count < min_keep || !m.Spans(best_mask)) return false;
  typename M::Fit f;
  const double refit_gate = ResidualGate(o, best_count);
  for (int rep = 0; rep < 4; ++rep) {
    if (!m.Start(best_mask, &f) || !m.Refine(best_mask, true, &f)) return false;
    Mask inliers = 0;
    for (int i = 0; i < n; ++i) {
      if (std::abs(m.Normalised(i, f)) <= refit_gate) inliers |= Mask{1} << i;
    }
    if (inliers == best_mask || Bits(inliers) < min_keep || !m.Spans(inliers)) break;
    best_mask = inliers;
  }
  out->used = best_mask;
  out->fit = f;
  out->consistent = Consistent(m, best_mask, f, o);
  out->found = true;
  return true;
}

// The search, for a full fit that failed Consistent: returns the chosen subset (found = false when
// nothing could be fitted). min_keep: fewest observations a kept subset may have. score_limit: the
// Score a subset must beat to be kept (the all-observation fit's): as a subset dropping k costs at
// least gate^2 k, only k < score_limit / gate^2 are searched (in line of sight, where the full fit
// fails by chance with chi^2 near its quantile, that is one drop, not every subset up to MaxDrop).
template <class M>
Choice<M> Search(const M& m, const SolverOptions& o, int min_keep, double score_limit = kInf) {
  Choice<M> c;
  const int n = m.size();
  int k_max = MaxDrop(n, min_keep, o);
  if (score_limit < kInf) {
    const double g2 = ResidualGate(o, n) * ResidualGate(o, n);
    while (k_max > 0 && !(g2 * k_max < score_limit)) --k_max;
  }
  if (k_max <= 0 || o.rejection == OutlierRejection::kNone) return c;
  bool complete = false;
  if (o.rejection != OutlierRejection::kRansac) {
    const long budget =
        o.rejection == OutlierRejection::kEnumerate ? kEnumerateBudget : kAutoEnumerateBudget;
    complete = Enumerate(m, o, k_max, budget, &c);
  }
  if (!c.consistent && !complete) {
    Choice<M> r;
    if (Ransac(m, o, std::max(min_keep, n - k_max), &r) && (r.consistent || !c.found)) c = r;
  }
  // Without a consistent subset the best one is offered only when what it drops is evidently
  // outlying; otherwise the caller keeps its all-observation fit.
  if (c.found && !c.consistent && !DropsAreOutliers(m, c.used, c.fit, o)) c.found = false;
  return c;
}

}  // namespace rtls::core::robust
