#include "core/toa_solver.h"

#include <Eigen/Dense>
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <limits>

#include "core/robust_estimator.h"

namespace rtls::core {
namespace {

constexpr int kMax = kMaxAnchorsPerEpoch;
constexpr double kInf = std::numeric_limits<double>::infinity();
constexpr double kCollinearRatio = 0.01;  // 2D: spread across / along the anchors' best line
constexpr double kCoplanarRatio = 0.02;   // 3D: spread off / along the anchors' best plane
constexpr double kMaxCondition = 1e10;    // of J^T W J at the solution
constexpr double kMirrorTie = 1.0;        // chi-square units: costs closer than this are a tie

template <int D>
using VecD = Eigen::Matrix<double, D, 1>;
template <int D>
using MatD = Eigen::Matrix<double, D, D>;

// One epoch's observations in solver form: coordinates shifted by the first anchor (keeps the
// squares of the linear start well conditioned for far-away site origins), weights 1 / sigma^2.
// 2D stores the squared height offset of each anchor in dz2.
template <int D>
struct Problem {
  int n = 0;
  VecD<D> a[kMax];
  double d[kMax];
  double w[kMax];
  double sigma[kMax];
  double dz2[kMax];
  Vec3 shift = Vec3::Zero();
  double height = 0.0;  // 2D only, shifted
};

int PopCount(std::uint32_t m) { return robust::Bits(m); }

template <int D>
bool Prepare(const RangeObservation* obs, int n, double height, Problem<D>* pr, SolveStatus* why) {
  if (obs == nullptr || n < 0 || n > kMax || !std::isfinite(height)) {
    *why = SolveStatus::kInvalidInput;
    return false;
  }
  pr->n = n;
  if (n > 0) pr->shift = obs[0].anchor;
  if (D == 2) pr->shift.z() = 0.0;
  pr->height = height;
  for (int i = 0; i < n; ++i) {
    const RangeObservation& o = obs[i];
    if (!o.anchor.allFinite() || !std::isfinite(o.range) || !std::isfinite(o.sigma) ||
        !(o.sigma > 0.0)) {
      *why = SolveStatus::kInvalidInput;
      return false;
    }
    const Vec3 a = o.anchor - pr->shift;
    pr->a[i] = a.template head<D>();
    const double s = EffectiveSigma(o);
    pr->sigma[i] = s;
    pr->w[i] = 1.0 / (s * s);
    pr->d[i] = o.range;
    const double dz = height - a.z();
    pr->dz2[i] = D == 2 ? dz * dz : 0.0;
  }
  if (n < D + 1) {
    *why = SolveStatus::kTooFewAnchors;
    return false;
  }
  return true;
}

// Smallest and largest eigenvalues of a symmetric DxD matrix, and the smallest's eigenvector.
template <int D>
void Extremes(const MatD<D>& m, double* lo, double* hi, VecD<D>* lo_vec) {
  Eigen::SelfAdjointEigenSolver<MatD<D>> es;
  es.computeDirect(m);
  *lo = es.eigenvalues()(0);
  *hi = es.eigenvalues()(D - 1);
  if (lo_vec) *lo_vec = es.eigenvectors().col(0);
}

// Anchors of the observations not in `mask` span the unknowns: not collinear (2D) / coplanar (3D).
// Also returns their centroid and the normal of their best line / plane.
template <int D>
bool GeometryOk(const Problem<D>& pr, std::uint32_t mask, VecD<D>* centroid, VecD<D>* normal) {
  VecD<D> sum = VecD<D>::Zero();
  MatD<D> sq = MatD<D>::Zero();
  int m = 0;
  for (int i = 0; i < pr.n; ++i) {
    if (mask >> i & 1u) continue;
    sum += pr.a[i];
    sq.noalias() += pr.a[i] * pr.a[i].transpose();
    ++m;
  }
  if (m < D + 1) return false;
  const VecD<D> c = sum / m;
  const MatD<D> scatter = sq / m - c * c.transpose();
  double lo = 0.0, hi = 0.0;
  VecD<D> nv;
  Extremes<D>(scatter, &lo, &hi, &nv);
  if (centroid) *centroid = c;
  if (normal) *normal = nv;
  const double ratio = D == 2 ? kCollinearRatio : kCoplanarRatio;
  return hi > 0.0 && lo > ratio * ratio * hi;
}

// Weighted linear least squares on the observations not in `mask` (see the header).
template <int D>
bool LinearStart(const Problem<D>& pr, std::uint32_t mask, VecD<D>* p) {
  double vs = 0.0, bs = 0.0;
  VecD<D> as = VecD<D>::Zero(), ab = VecD<D>::Zero();
  MatD<D> aa = MatD<D>::Zero();
  for (int i = 0; i < pr.n; ++i) {
    if (mask >> i & 1u) continue;
    const double di = pr.d[i];
    const double v = pr.w[i] / std::max(di * di, 1.0);
    const VecD<D>& a = pr.a[i];
    const double b = di * di - pr.dz2[i] - a.squaredNorm();
    vs += v;
    bs += v * b;
    as += v * a;
    ab += (v * b) * a;
    aa.noalias() += v * a * a.transpose();
  }
  if (!(vs > 0.0)) return false;
  const MatD<D> c = aa - as * as.transpose() / vs;
  const VecD<D> q = ab - as * (bs / vs);
  double det = c.determinant();
  if (!(std::abs(det) > 1e-300)) return false;
  const VecD<D> sol = -0.5 * (c.inverse() * q);
  if (!sol.allFinite()) return false;
  *p = sol;
  return true;
}

// The linear start's sums, per observation and in total, so that the start of a subset is the
// total minus the dropped observations' terms: O(k) per subset instead of O(n).
template <int D>
struct LinearSums {
  double vs = 0.0;
  double bs = 0.0;
  VecD<D> as = VecD<D>::Zero();
  VecD<D> ab = VecD<D>::Zero();
  MatD<D> aa = MatD<D>::Zero();
  void Add(const LinearSums& o, double sign) {
    vs += sign * o.vs;
    bs += sign * o.bs;
    as += sign * o.as;
    ab += sign * o.ab;
    aa += sign * o.aa;
  }
};

template <int D>
struct LinearTerms {
  LinearSums<D> total;
  LinearSums<D> term[kMax];
};

template <int D>
void PrepareLinear(const Problem<D>& pr, LinearTerms<D>* lt) {
  lt->total = LinearSums<D>();
  for (int i = 0; i < pr.n; ++i) {
    const double di = pr.d[i];
    const double v = pr.w[i] / std::max(di * di, 1.0);
    const VecD<D>& a = pr.a[i];
    const double b = di * di - pr.dz2[i] - a.squaredNorm();
    LinearSums<D>& t = lt->term[i];
    t.vs = v;
    t.bs = v * b;
    t.as = v * a;
    t.ab = (v * b) * a;
    t.aa = v * a * a.transpose();
    lt->total.Add(t, 1.0);
  }
}

// The linear start of the observations not in `mask` from the precomputed terms.
template <int D>
bool LinearStartFrom(const LinearTerms<D>& lt, int n, std::uint32_t mask, VecD<D>* p) {
  LinearSums<D> s = lt.total;
  for (int i = 0; i < n; ++i) {
    if (mask >> i & 1u) s.Add(lt.term[i], -1.0);
  }
  if (!(s.vs > 0.0)) return false;
  const MatD<D> c = s.aa - s.as * s.as.transpose() / s.vs;
  const VecD<D> q = s.ab - s.as * (s.bs / s.vs);
  const double det = c.determinant();
  if (!(std::abs(det) > 1e-300)) return false;
  const VecD<D> sol = -0.5 * (c.inverse() * q);
  if (!sol.allFinite()) return false;
  *p = sol;
  return true;
}

template <int D>
struct GnFit {
  VecD<D> p = VecD<D>::Zero();
  MatD<D> h = MatD<D>::Zero();  // J^T W J at p (undamped)
  double cost = kInf;           // sum of w r^2 (with the extra weights)
  double res[kMax];             // r_i = d_i - |p - a_i| for every observation (masked ones too)
  int iterations = 0;
  bool converged = false;
};

// Residuals, cost and normal equations at p over the observations not in `mask`; residuals of the
// masked ones are computed too (the robust tests need them). `extra` are IRLS weights or null.
// `curv` (optional) gets sum w r (I - j j^T) / |p - a|: the second-order term Gauss-Newton drops.
template <int D>
double Accumulate(const Problem<D>& pr, std::uint32_t mask, const double* extra, const VecD<D>& p,
                  MatD<D>* h, VecD<D>* g, double* res, MatD<D>* curv = nullptr) {
  MatD<D> hh = MatD<D>::Zero();
  MatD<D> cc = MatD<D>::Zero();
  VecD<D> gg = VecD<D>::Zero();
  double cost = 0.0;
  for (int i = 0; i < pr.n; ++i) {
    const VecD<D> diff = p - pr.a[i];
    const double dist = std::sqrt(diff.squaredNorm() + pr.dz2[i]);
    const double r = pr.d[i] - dist;
    res[i] = r;
    if (mask >> i & 1u) continue;
    const double w = extra ? pr.w[i] * extra[i] : pr.w[i];
    const VecD<D> j = dist > 1e-9 ? VecD<D>(diff / dist) : VecD<D>::Zero();
    hh.noalias() += w * j * j.transpose();
    gg += (w * r) * j;
    cost += w * r * r;
    if (curv && dist > 1e-9) {
      cc.noalias() += (w * r / dist) * (MatD<D>::Identity() - j * j.transpose());
    }
  }
  if (curv) *curv = cc;
  *h = hh;
  *g = gg;
  return cost;
}

template <int D>
double CostAt(const Problem<D>& pr, std::uint32_t mask, const VecD<D>& p) {
  double cost = 0.0;
  for (int i = 0; i < pr.n; ++i) {
    if (mask >> i & 1u) continue;
    const double r = pr.d[i] - std::sqrt((p - pr.a[i]).squaredNorm() + pr.dz2[i]);
    cost += pr.w[i] * r * r;
  }
  return cost;
}

// Gauss-Newton from p0; LM damping after a step that raised the cost. False on a numerical failure.
template <int D>
bool GaussNewton(const Problem<D>& pr, std::uint32_t mask, const double* extra, const VecD<D>& p0,
                 const SolverOptions& opt, GnFit<D>* fit) {
  double buf[kMax];
  VecD<D> p = p0;
  MatD<D> h;
  VecD<D> g, best_g = VecD<D>::Zero();
  MatD<D> best_curv = MatD<D>::Zero();
  double lambda = 0.0;
  fit->cost = kInf;
  fit->converged = false;
  const int max_it = std::max(1, opt.max_iterations);
  int it = 0;
  for (; it < max_it; ++it) {
    MatD<D> curv;
    const double cost = Accumulate<D>(pr, mask, extra, p, &h, &g, buf, &curv);
    if (!std::isfinite(cost)) return false;
    if (cost > fit->cost * (1.0 + 1e-12)) {
      // The last step raised the cost: back to the best point, with more damping.
      p = fit->p;
      h = fit->h;
      g = best_g;
      curv = best_curv;
      lambda = lambda == 0.0 ? 1e-3 : lambda * 10.0;
    } else {
      // Function tolerance: in a weakly determined direction (height in 3D) Gauss-Newton converges
      // only linearly; once a step gains less than 1e-9 of the cost the point is final.
      const bool flat = fit->cost - cost <= 1e-9 * cost && fit->cost < kInf;
      fit->p = p;
      fit->h = h;
      best_g = g;
      best_curv = curv;
      fit->cost = cost;
      if (flat) {
        std::copy(buf, buf + pr.n, fit->res);
        fit->converged = true;
        ++it;
        break;
      }
      std::copy(buf, buf + pr.n, fit->res);
      lambda = lambda > 1e-9 ? lambda * 0.1 : 0.0;
    }
    // Newton's matrix H - curv where it is positive definite (quadratic convergence even where a
    // residual meets a strongly curved range, e.g. a tag near the plane of some anchors), else
    // Gauss-Newton's H; damped after a failed step.
    MatD<D> a = h - curv;
    if (!(a.determinant() > 0.0 && a(0, 0) > 0.0 &&
          (D == 2 || a.template topLeftCorner<2, 2>().determinant() > 0.0)))
      a = h;
    if (lambda > 0.0) a.diagonal() *= (1.0 + lambda);
    const double det = a.determinant();
    if (!(std::abs(det) > 1e-300)) return false;
    const VecD<D> step = a.inverse() * g;
    if (!step.allFinite()) return false;
    p += step;
    // Converged when the step is below the tolerance, or below 1e-4 of the position's standard
    // error in every direction (step^T H step < 1e-8: a weakly determined height in 3D would
    // otherwise need many linearly converging steps).
    if (step.norm() < opt.step_tolerance || step.dot(h * step) < 1e-8) {
      fit->p = p;  // the last step is below tolerance: keep its point, h and res are still valid
      fit->converged = true;
      ++it;
      break;
    }
  }
  fit->iterations = it;
  return true;
}

template <int D>
Vec3 ToSite(const Problem<D>& pr, const VecD<D>& p) {
  Vec3 out;
  if constexpr (D == 2) {
    out = Vec3(p.x() + pr.shift.x(), p.y() + pr.shift.y(), pr.height);
  } else {
    out = p + pr.shift;
  }
  return out;
}

// The TOA model of the robust estimator (core/robust_estimator.h). Its masks name the used
// observations; the solver's own masks (Accumulate, GaussNewton, GeometryOk) name the dropped ones.
template <int D>
struct ToaModel {
  using Fit = GnFit<D>;
  static constexpr int kUnknowns = D;
  static constexpr int kSample = D + 1;        // a minimal linear start
  static constexpr bool kDelayOnly = true;     // NLOS only lengthens a range
  static constexpr double kSampleSlack = 2.0;  // a minimal start is noisy: a loose consensus gate
  // Kept ranges are gated raw (|r| / sigma), not leverage-standardised: measured on
  // tests/core/toa_monte_carlo_test.cc, the standardised gate (tighter by sqrt(1 - h) ~ 0.87)
  // fails the true subset more often when 2 of 8 links are NLOS and the search then drops a LOS
  // range too (RMSE / CRB 1.254 vs 1.213 in 2D), and costs in LOS (1.0084 vs 1.0044).
  static constexpr bool kLeverageGate = false;

  const Problem<D>* pr = nullptr;
  const LinearTerms<D>* lt = nullptr;
  const SolverOptions* opt = nullptr;
  std::uint32_t all = 0;

  int size() const { return pr->n; }
  bool Start(std::uint32_t used, Fit* f) const {
    VecD<D> p;
    if (!LinearStartFrom<D>(*lt, pr->n, all & ~used, &p)) return false;
    f->p = p;
    f->cost = 0.0;
    for (int i = 0; i < pr->n; ++i) {
      f->res[i] = pr->d[i] - std::sqrt((p - pr->a[i]).squaredNorm() + pr->dz2[i]);
      if (used >> i & 1u) f->cost += pr->w[i] * f->res[i] * f->res[i];
    }
    return true;
  }
  bool Hypothesis(std::uint32_t sample, Fit* f) const { return Start(sample, f); }
  bool Refine(std::uint32_t used, bool /*search*/, Fit* f) const {
    const VecD<D> p0 = f->p;
    return GaussNewton<D>(*pr, all & ~used, nullptr, p0, *opt, f);
  }
  bool Spans(std::uint32_t used) const { return GeometryOk<D>(*pr, all & ~used, nullptr, nullptr); }
  double Normalised(int i, const Fit& f) const { return f.res[i] / pr->sigma[i]; }
  double Chi2(std::uint32_t used, const Fit& f) const {
    double c = 0.0;
    for (int i = 0; i < pr->n; ++i) {
      if (used >> i & 1u) c += pr->w[i] * f.res[i] * f.res[i];
    }
    return c;
  }
  double Leverage(int i, std::uint32_t /*used*/, const Fit& f) const {
    const VecD<D> diff = f.p - pr->a[i];
    const double dist = std::sqrt(diff.squaredNorm() + pr->dz2[i]);
    if (!(dist > 1e-9)) return 0.0;
    const VecD<D> j = diff / dist;
    const double det = f.h.determinant();
    if (!(std::abs(det) > 1e-300)) return 0.0;
    return pr->w[i] * j.dot(f.h.inverse() * j);
  }
};

// Huber / Cauchy by iteratively reweighted refits of the kept observations.
template <int D>
void Irls(const Problem<D>& pr, std::uint32_t mask, const SolverOptions& opt, GnFit<D>* fit) {
  double extra[kMax];
  for (int round = 0; round < 5; ++round) {
    for (int i = 0; i < pr.n; ++i) extra[i] = robust::LossWeight(opt, fit->res[i] / pr.sigma[i]);
    GnFit<D> next;
    if (!GaussNewton<D>(pr, mask, extra, fit->p, opt, &next)) return;
    const double moved = (next.p - fit->p).norm();
    *fit = next;
    if (moved < opt.step_tolerance) break;
  }
}

// Convex hull of the used anchors' xy (Andrew's monotone chain) and how far p lies outside it.
double OutsideHull(const RangeObservation* obs, int n, std::uint32_t mask, const Vec3& p) {
  Vec2 pts[kMax];
  int m = 0;
  for (int i = 0; i < n; ++i) {
    if (!(mask >> i & 1u)) pts[m++] = obs[i].anchor.head<2>();
  }
  std::sort(pts, pts + m, [](const Vec2& a, const Vec2& b) {
    return a.x() < b.x() || (a.x() == b.x() && a.y() < b.y());
  });
  Vec2 hull[2 * kMax];
  int h = 0;
  auto cross = [](const Vec2& o, const Vec2& a, const Vec2& b) {
    return (a.x() - o.x()) * (b.y() - o.y()) - (a.y() - o.y()) * (b.x() - o.x());
  };
  for (int i = 0; i < m; ++i) {
    while (h >= 2 && cross(hull[h - 2], hull[h - 1], pts[i]) <= 0.0) --h;
    hull[h++] = pts[i];
  }
  for (int i = m - 2, lower = h + 1; i >= 0; --i) {
    while (h >= lower && cross(hull[h - 2], hull[h - 1], pts[i]) <= 0.0) --h;
    hull[h++] = pts[i];
  }
  --h;  // the last point repeats the first
  if (h < 3) return 0.0;
  // Counter-clockwise hull: the largest outward distance to an edge's line (0 when inside).
  const Vec2 q = p.head<2>();
  double out = 0.0;
  for (int i = 0; i < h; ++i) {
    const Vec2 e = hull[(i + 1) % h] - hull[i];
    const double len = e.norm();
    if (len <= 0.0) continue;
    out = std::max(out, -cross(hull[i], hull[(i + 1) % h], q) / len);
  }
  return out;
}

template <int D>
Solution Solve(const RangeObservation* obs, int n, double height, const SolverOptions& opt,
               const Vec3* initial) {
  Solution sol;
  Problem<D> pr;
  SolveStatus why = SolveStatus::kInvalidInput;
  if (!Prepare<D>(obs, n, height, &pr, &why)) {
    sol.status = why;
    return sol;
  }
  if (initial && !initial->allFinite()) return sol;  // kInvalidInput
  const std::uint32_t none = 0;
  VecD<D> centroid, normal;
  if (!GeometryOk<D>(pr, none, &centroid, &normal)) {
    sol.status = SolveStatus::kDegenerateGeometry;
    return sol;
  }

  GnFit<D> best;
  VecD<D> start;
  if (initial) {
    start = (*initial - pr.shift).template head<D>();
  } else if (!LinearStart<D>(pr, none, &start)) {
    sol.status = SolveStatus::kDegenerateGeometry;
    return sol;
  }
  if (!GaussNewton<D>(pr, none, nullptr, start, opt, &best)) {
    sol.status = SolveStatus::kDegenerateGeometry;
    return sol;
  }
  if constexpr (D == 3) {
    // The reflection in the anchors' best plane (see the header): refine it when not clearly worse.
    const VecD<D> mirror = best.p - 2.0 * (best.p - centroid).dot(normal) * normal;
    const double floor_cost = std::max(best.cost, static_cast<double>(n - D));
    if ((mirror - best.p).norm() > 1e-3 && CostAt<D>(pr, none, mirror) < 10.0 * floor_cost) {
      GnFit<D> other;
      if (GaussNewton<D>(pr, none, nullptr, mirror, opt, &other) && other.converged &&
          (other.p - best.p).norm() > 1e-3) {
        const bool tie = std::abs(other.cost - best.cost) < kMirrorTie;
        if (tie ? other.p.z() < best.p.z() : other.cost < best.cost) best = other;
      }
    }
  }

  std::uint32_t mask = 0;
  if (opt.rejection != OutlierRejection::kNone) {
    LinearTerms<D> lt;
    ToaModel<D> model;
    model.pr = &pr;
    model.lt = &lt;
    model.opt = &opt;
    model.all = robust::AllMask(n);
    if (!robust::Consistent(model, model.all, best, opt)) {
      PrepareLinear<D>(pr, &lt);  // only the search's starts need it
      // Keep at least dims + 2 (dims + 1 when the caller sets max_rejected).
      const int min_keep = opt.max_rejected < 0 ? D + 2 : D + 1;
      // Evidence: the subset must beat the all-anchor fit by more than a gate^2 per drop.
      const double all_score = robust::Score(model, model.all, best, opt);
      const robust::Choice<ToaModel<D>> c = robust::Search(model, opt, min_keep, all_score);
      if (c.found && robust::Score(model, c.used, c.fit, opt) < all_score) {
        best = c.fit;
        mask = model.all & ~c.used;
      }
    }
  }
  // The kept anchors must still span the unknowns (a RANSAC consensus or a fallback may not).
  if (mask != 0 && !GeometryOk<D>(pr, mask, nullptr, nullptr)) {
    sol.status = SolveStatus::kDegenerateGeometry;
    return sol;
  }
  if (opt.loss != RobustLoss::kNone) Irls<D>(pr, mask, opt, &best);

  // Covariance and conditioning at the solution.
  double lo = 0.0, hi = 0.0;
  Extremes<D>(best.h, &lo, &hi, nullptr);
  if (!(lo > 0.0) || hi > kMaxCondition * lo) {
    sol.status = SolveStatus::kDegenerateGeometry;
    return sol;
  }
  const MatD<D> cov = best.h.inverse();
  sol.pos = ToSite<D>(pr, best.p);
  sol.cov = Mat3::Zero();
  sol.cov.template topLeftCorner<D, D>() = cov;
  sol.rejected = mask;
  sol.used = n - PopCount(mask);
  double ss = 0.0;
  for (int i = 0; i < n; ++i) {
    if (!(mask >> i & 1u)) ss += best.res[i] * best.res[i];
  }
  sol.residual_rms = std::sqrt(ss / std::max(1, sol.used));
  sol.iterations = best.iterations;
  sol.status = best.converged ? SolveStatus::kOk : SolveStatus::kNotConverged;
  if (sol.ok() && opt.coverage_margin > 0.0 &&
      OutsideHull(obs, n, mask, sol.pos) > opt.coverage_margin) {
    sol.status = SolveStatus::kOutsideCoverage;
  }
  return sol;
}

template <int D>
Solution SolveLinear(const RangeObservation* obs, int n, double height) {
  Solution sol;
  Problem<D> pr;
  SolveStatus why = SolveStatus::kInvalidInput;
  if (!Prepare<D>(obs, n, height, &pr, &why)) {
    sol.status = why;
    return sol;
  }
  VecD<D> p;
  if (!GeometryOk<D>(pr, 0, nullptr, nullptr) || !LinearStart<D>(pr, 0, &p)) {
    sol.status = SolveStatus::kDegenerateGeometry;
    return sol;
  }
  sol.pos = ToSite<D>(pr, p);
  sol.used = n;
  sol.status = SolveStatus::kOk;
  return sol;
}

}  // namespace

Solution SolveToa2D(const RangeObservation* obs, int n, double height, const SolverOptions& options,
                    const Vec3* initial) {
  return Solve<2>(obs, n, height, options, initial);
}

Solution SolveToa3D(const RangeObservation* obs, int n, const SolverOptions& options,
                    const Vec3* initial) {
  return Solve<3>(obs, n, 0.0, options, initial);
}

Solution SolveToaLinear2D(const RangeObservation* obs, int n, double height) {
  return SolveLinear<2>(obs, n, height);
}

Solution SolveToaLinear3D(const RangeObservation* obs, int n) {
  return SolveLinear<3>(obs, n, 0.0);
}

double NlosSigmaFactor(double power_gap_db) {
  if (!std::isfinite(power_gap_db)) return 1.0;
  return std::clamp(1.0 + 0.5 * (power_gap_db - 3.0), 1.0, 5.0);
}

double EffectiveSigma(const RangeObservation& obs) {
  if (std::isfinite(obs.power_gap_db)) return obs.sigma * NlosSigmaFactor(obs.power_gap_db);
  return obs.nlos_hint ? obs.sigma * kNlosHintSigmaFactor : obs.sigma;
}

double ToaResidual(const RangeObservation& obs, const Vec3& p, Vec3* jacobian) {
  const Vec3 diff = p - obs.anchor;
  const double dist = diff.norm();
  if (jacobian) *jacobian = dist > 0.0 ? Vec3(-diff / dist) : Vec3::Zero();
  return obs.range - dist;
}

}  // namespace rtls::core
