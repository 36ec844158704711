#include "core/batch/anchor_survey.h"

#include <ceres/ceres.h>

#include <algorithm>
#include <cmath>
#include <map>
#include <utility>
#include <vector>

#include "core/batch/range_cost.h"

namespace rtls::core {
namespace {

// r = (d - |a_i - a_j| - delta_i - delta_j) / sigma.
class AnchorLinkCost {
 public:
  AnchorLinkCost(double range, double sigma) : range_(range), inv_sigma_(1.0 / sigma) {}

  template <typename T>
  bool operator()(const T* ai, const T* aj, const T* di, const T* dj, T* residual) const {
    const T dist = batch::SafeNorm(ai[0] - aj[0], ai[1] - aj[1], ai[2] - aj[2]);
    residual[0] = (T(range_) - dist - di[0] - dj[0]) * T(inv_sigma_);
    return true;
  }

  static ceres::CostFunction* Create(double range, double sigma) {
    return new ceres::AutoDiffCostFunction<AnchorLinkCost, 1, 3, 3, 1, 1>(
        new AnchorLinkCost(range, sigma));
  }

 private:
  double range_;
  double inv_sigma_;
};

// Linear constraints on one position: r_k = n_k . (a - a0) / sigma for the given unit normals
// (the gauge's axis and plane conditions, and the height prior with n = z).
template <int kN>
class NormalPriorCost {
 public:
  NormalPriorCost(const Vec3& a0, const Eigen::Matrix<double, 3, kN>& normals, double sigma)
      : a0_(a0), normals_(normals), inv_sigma_(1.0 / sigma) {}

  template <typename T>
  bool operator()(const T* a, T* residual) const {
    for (int k = 0; k < kN; ++k) {
      T r = T(0.0);
      for (int c = 0; c < 3; ++c) r += T(normals_(c, k)) * (a[c] - T(a0_[c]));
      residual[k] = r * T(inv_sigma_);
    }
    return true;
  }

  static ceres::CostFunction* Create(const Vec3& a0, const Eigen::Matrix<double, 3, kN>& normals,
                                     double sigma) {
    return new ceres::AutoDiffCostFunction<NormalPriorCost, kN, 3>(
        new NormalPriorCost(a0, normals, sigma));
  }

 private:
  Vec3 a0_;
  Eigen::Matrix<double, 3, kN> normals_;
  double inv_sigma_;
};

// r = delta / sigma.
class DelayPriorCost {
 public:
  explicit DelayPriorCost(double sigma) : inv_sigma_(1.0 / sigma) {}
  template <typename T>
  bool operator()(const T* delta, T* residual) const {
    residual[0] = delta[0] * T(inv_sigma_);
    return true;
  }
  static ceres::CostFunction* Create(double sigma) {
    return new ceres::AutoDiffCostFunction<DelayPriorCost, 1, 1>(new DelayPriorCost(sigma));
  }

 private:
  double inv_sigma_;
};

// A gauge condition's sigma: tight enough to act as a constraint, loose enough for the solver.
constexpr double kGaugeSigma = 1e-5;  // m

AnchorSurvey Fail(AnchorSurvey s, SolveStatus status, std::string message) {
  s.status = status;
  s.message = std::move(message);
  return s;
}

double Median(std::vector<double> v) {
  const std::size_t mid = v.size() / 2;
  std::nth_element(v.begin(), v.begin() + static_cast<std::ptrdiff_t>(mid), v.end());
  return v[mid];
}

}  // namespace

AnchorSurvey SurveyAnchors(const std::vector<Vec3>& initial, const std::vector<bool>& fixed,
                           const std::vector<AnchorRangeSample>& ranges,
                           const SurveyOptions& options) {
  AnchorSurvey out;
  const std::size_t m = initial.size();
  out.pos = initial;
  out.cov.assign(m, Mat3::Zero());
  out.delay.assign(m, 0.0);
  out.delay_sigma.assign(m, 0.0);
  out.ranges_per_anchor.assign(m, 0);
  if (fixed.size() != m) return Fail(out, SolveStatus::kInvalidInput, "fixed: one flag per anchor");
  if (!(options.range_sigma > 0.0)) {
    return Fail(out, SolveStatus::kInvalidInput, "range_sigma: expected a positive number");
  }
  for (std::size_t j = 0; j < m; ++j) {
    if (!initial[j].allFinite()) {
      return Fail(out, SolveStatus::kInvalidInput,
                  "anchors[" + std::to_string(j) + "].pos: expected finite numbers");
    }
  }
  const SurveyGauge& g = options.gauge;
  const auto in_range = [m](int i) { return i >= 0 && static_cast<std::size_t>(i) < m; };
  const int n_fixed = static_cast<int>(std::count(fixed.begin(), fixed.end(), true));
  const bool use_gauge = g.origin >= 0 || g.axis >= 0 || g.plane >= 0;
  if (use_gauge) {
    if (!in_range(g.origin) || !in_range(g.axis) || !in_range(g.plane) || g.origin == g.axis ||
        g.origin == g.plane || g.axis == g.plane) {
      return Fail(out, SolveStatus::kInvalidInput,
                  "gauge: origin, axis and plane must be three different anchors");
    }
  } else if (n_fixed < 3) {
    return Fail(
        out, SolveStatus::kInvalidInput,
        "gauge: three or more surveyed anchors, or an origin, axis and plane, are needed (" +
            std::to_string(n_fixed) + " surveyed)");
  }

  // Samples by unordered pair, gated about the pair's median.
  std::map<std::pair<int, int>, std::vector<const AnchorRangeSample*>> by_pair;
  for (const AnchorRangeSample& r : ranges) {
    if (!in_range(r.from) || !in_range(r.to) || r.from == r.to || !std::isfinite(r.d) ||
        !(r.d > 0.0)) {
      continue;
    }
    by_pair[{std::min(r.from, r.to), std::max(r.from, r.to)}].push_back(&r);
  }
  std::vector<const AnchorRangeSample*> used;
  for (auto& [pair, samples] : by_pair) {
    std::vector<double> d;
    d.reserve(samples.size());
    for (const auto* s : samples) d.push_back(s->d);
    const double med = Median(d);
    for (const auto* s : samples) {
      if (options.gate > 0.0 && std::abs(s->d - med) > options.gate) {
        ++out.ranges_gated;
        continue;
      }
      used.push_back(s);
    }
  }
  if (used.empty()) return Fail(out, SolveStatus::kTooFewAnchors, "ranges: none usable");

  // Parameter blocks; Ceres keeps pointers to them.
  std::vector<double> pos(3 * m), delay(m, 0.0);
  for (std::size_t j = 0; j < m; ++j) {
    for (int k = 0; k < 3; ++k) pos[3 * j + static_cast<std::size_t>(k)] = initial[j][k];
  }
  ceres::Problem problem;
  double sq_before = 0.0;
  for (const AnchorRangeSample* s : used) {
    const auto i = static_cast<std::size_t>(s->from), j = static_cast<std::size_t>(s->to);
    problem.AddResidualBlock(AnchorLinkCost::Create(s->d, options.range_sigma),
                             batch::MakeLoss(options.loss, options.loss_scale), &pos[3 * i],
                             &pos[3 * j], &delay[i], &delay[j]);
    const double e = s->d - (initial[i] - initial[j]).norm();
    sq_before += e * e;
    ++out.ranges_per_anchor[i];
    ++out.ranges_per_anchor[j];
    ++out.ranges_used;
  }

  std::vector<bool> solved(m, false);  // position estimated (its covariance is wanted)
  for (std::size_t j = 0; j < m; ++j) {
    if (out.ranges_per_anchor[j] == 0) continue;
    double* a = &pos[3 * j];
    const bool held = use_gauge ? static_cast<int>(j) == g.origin : static_cast<bool>(fixed[j]);
    if (held) {
      problem.SetParameterBlockConstant(a);
    } else {
      solved[j] = true;
      if (options.height_prior_sigma > 0.0) {
        problem.AddResidualBlock(
            NormalPriorCost<1>::Create(initial[j], Vec3::UnitZ(), options.height_prior_sigma),
            nullptr, a);
      }
    }
    if (options.estimate_delays) {
      problem.AddResidualBlock(DelayPriorCost::Create(options.delay_prior_sigma), nullptr,
                               &delay[j]);
    } else {
      problem.SetParameterBlockConstant(&delay[j]);
    }
  }
  if (use_gauge) {
    const auto o = static_cast<std::size_t>(g.origin), x = static_cast<std::size_t>(g.axis),
               p = static_cast<std::size_t>(g.plane);
    if (out.ranges_per_anchor[o] == 0 || out.ranges_per_anchor[x] == 0 ||
        out.ranges_per_anchor[p] == 0) {
      return Fail(out, SolveStatus::kTooFewAnchors,
                  "gauge: the origin, axis and plane anchors need ranges");
    }
    const Vec3 u = initial[x] - initial[o];
    const Vec3 w = initial[p] - initial[o];
    const Vec3 nrm = u.cross(w);
    if (u.norm() < 1e-6 || nrm.norm() < 1e-6 * u.norm() * w.norm()) {
      return Fail(out, SolveStatus::kDegenerateGeometry,
                  "gauge: the origin, axis and plane anchors are collinear");
    }
    // Axis anchor: no motion across the axis (two normals); plane anchor: none out of the plane.
    Eigen::Matrix<double, 3, 2> across;
    across.col(0) = nrm.normalized();
    across.col(1) = nrm.cross(u).normalized();
    problem.AddResidualBlock(NormalPriorCost<2>::Create(initial[x], across, kGaugeSigma), nullptr,
                             &pos[3 * x]);
    problem.AddResidualBlock(NormalPriorCost<1>::Create(initial[p], nrm.normalized(), kGaugeSigma),
                             nullptr, &pos[3 * p]);
  }

  const ceres::Solver::Options solver_options =
      batch::BatchSolverOptions(ceres::DENSE_QR, options.max_iterations);
  ceres::Solver::Summary summary;
  ceres::Solve(solver_options, &problem, &summary);

  for (std::size_t j = 0; j < m; ++j) {
    out.pos[j] = Vec3(pos[3 * j], pos[3 * j + 1], pos[3 * j + 2]);
    out.delay[j] = delay[j];
  }
  double sq_after = 0.0;
  std::map<std::pair<int, int>, SurveyPair> pairs;
  for (const AnchorRangeSample* s : used) {
    const auto i = static_cast<std::size_t>(s->from), j = static_cast<std::size_t>(s->to);
    const double before = s->d - (initial[i] - initial[j]).norm();
    const double after = s->d - (out.pos[i] - out.pos[j]).norm() - delay[i] - delay[j];
    sq_after += after * after;
    SurveyPair& p = pairs[{std::min(s->from, s->to), std::max(s->from, s->to)}];
    p.a = std::min(s->from, s->to);
    p.b = std::max(s->from, s->to);
    ++p.n;
    p.before += before;
    p.after += after;
  }
  for (auto& [key, p] : pairs) {
    p.before /= p.n;
    p.after /= p.n;
    out.pairs.push_back(p);
  }
  out.rms_before = std::sqrt(sq_before / out.ranges_used);
  out.rms_after = std::sqrt(sq_after / out.ranges_used);
  if (summary.termination_type == ceres::FAILURE ||
      summary.termination_type == ceres::NO_CONVERGENCE) {
    return Fail(out, SolveStatus::kNotConverged, "solver: " + summary.message);
  }

  // A pseudo-inverse where the ranges leave a direction open
  ceres::Covariance covariance(batch::PseudoInverseCovarianceOptions());
  std::vector<std::pair<const double*, const double*>> blocks;
  int n_params = 0;
  for (std::size_t j = 0; j < m; ++j) {
    if (solved[j]) {
      blocks.emplace_back(&pos[3 * j], &pos[3 * j]);
      n_params += 3;
    }
    if (options.estimate_delays && out.ranges_per_anchor[j] > 0) {
      blocks.emplace_back(&delay[j], &delay[j]);
      n_params += 1;
    }
  }
  if (!blocks.empty() && !covariance.Compute(blocks, &problem)) {
    return Fail(out, SolveStatus::kDegenerateGeometry,
                "covariance: the ranges do not determine every anchor (too few links)");
  }
  // Whitened residuals: the covariance is a-priori in metres; scaled up by chi^2 per dof when the
  // residuals scatter more than range_sigma says.
  const int dof = out.ranges_used - n_params;
  const double chi2_scale = batch::Chi2Scale(sq_after, options.range_sigma, dof);
  for (std::size_t j = 0; j < m; ++j) {
    if (solved[j]) {
      Eigen::Matrix<double, 3, 3, Eigen::RowMajor> c;
      covariance.GetCovarianceBlock(&pos[3 * j], &pos[3 * j], c.data());
      out.cov[j] = c * chi2_scale;
    }
    if (options.estimate_delays && out.ranges_per_anchor[j] > 0) {
      double var = 0.0;
      covariance.GetCovarianceBlock(&delay[j], &delay[j], &var);
      out.delay_sigma[j] = std::sqrt(std::max(var, 0.0) * chi2_scale);
    }
  }
  out.status = SolveStatus::kOk;
  return out;
}

}  // namespace rtls::core
