// TDOA solvers: one generic Levenberg-Marquardt core over two measurement models (arrivals with the
// emission time as a nuisance unknown, and independent pairs), plus the shared linear start and the
// outlier rejection (enumeration of subsets, RANSAC). Everything lives on the stack: at most
// kMaxAnchorsPerEpoch observations, fixed-size Eigen matrices.
#include "core/tdoa_solver.h"

#include <Eigen/Cholesky>
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <limits>

namespace rtls::core {
namespace {

constexpr int kMax = kMaxAnchorsPerEpoch;
using Mask = std::uint32_t;

constexpr double kInf = std::numeric_limits<double>::infinity();
// Reciprocal condition number below which normal equations count as singular.
constexpr double kMinRcond = 1e-12;
// m^2: a position variance beyond (1 km)^2 means the geometry does not determine the fix.
constexpr double kMaxVariance = 1e6;
// Subset fits kAuto enumerates before it hands over to RANSAC; kEnumerate's own hard cap.
constexpr long kAutoEnumerateBudget = 256;
constexpr long kEnumerateBudget = 4096;
constexpr int kRansacMaxIterations = 200;
constexpr int kRansacMinIterations = 32;

int Bits(Mask m) {
  int c = 0;
  for (; m != 0; m &= m - 1) ++c;
  return c;
}
Mask AllMask(int n) { return n >= 32 ? ~Mask{0} : ((Mask{1} << n) - 1); }
bool Has(Mask m, int i) { return ((m >> i) & 1u) != 0; }

// C(n, k) saturated at a large value (only compared with the budgets).
long Choose(int n, int k) {
  if (k < 0 || k > n) return 0;
  long c = 1;
  for (int i = 1; i <= k; ++i) {
    c = c * (n - k + i) / i;
    if (c > (1L << 40)) return 1L << 40;
  }
  return c;
}

// Robust cost of a normalised squared residual u2 = (r / sigma)^2 (equal to u2 near 0) and its IRLS
// weight d cost / d u2.
void Loss(const SolverOptions& o, double u2, double* cost, double* weight) {
  const double c = o.loss_scale > 0.0 ? o.loss_scale : 1.5;
  const double c2 = c * c;
  switch (o.loss) {
    case RobustLoss::kHuber:
      if (u2 <= c2) {
        *cost = u2;
        *weight = 1.0;
      } else {
        const double u = std::sqrt(u2);
        *cost = 2.0 * c * u - c2;
        *weight = c / u;
      }
      return;
    case RobustLoss::kCauchy:
      *cost = c2 * std::log1p(u2 / c2);
      *weight = 1.0 / (1.0 + u2 / c2);
      return;
    case RobustLoss::kNone:
      break;
  }
  *cost = u2;
  *weight = 1.0;
}

// Unit vector from a to p, zero at a itself (where the range has no gradient).
Vec3 UnitFrom(const Vec3& a, const Vec3& p, double* dist) {
  const Vec3 d = p - a;
  *dist = d.norm();
  return *dist > 1e-9 ? Vec3(d / *dist) : Vec3::Zero();
}

// Linear start from (pseudo-)arrivals rho_i = |p - a_i| + b of `m` anchors: eq. 5 centred on the
// earliest one, r. With a'_i = a_i - a_r, d_i = rho_i - rho_r:  2 a'_i . p' + 2 d_i R_r = |a'_i|^2 - d_i^2,
// p' = p - a_r; in 2D the known z part 2 a'_iz (h - z_r) moves to the right. Returns false when the
// anchors cannot determine p (collinear in 2D, coplanar in 3D, too few).
template <int D>
bool LinearStart(const Vec3* anc, const double* rho, const double* sig, int m, double height,
                 Vec3* out) {
  if (m < D + 1) return false;
  using MatA = Eigen::Matrix<double, D + 1, D + 1>;
  using VecA = Eigen::Matrix<double, D + 1, 1>;
  using MatP = Eigen::Matrix<double, D, D>;
  using VecP = Eigen::Matrix<double, D, 1>;
  int r = 0;
  for (int i = 1; i < m; ++i) {
    if (rho[i] < rho[r]) r = i;
  }
  const Vec3 ar = anc[r];
  const double hz = height - ar.z();
  MatA n_full = MatA::Zero();
  VecA t_full = VecA::Zero();
  MatP n_pos = MatP::Zero();
  VecP t_u = VecP::Zero();
  VecP t_v = VecP::Zero();
  for (int i = 0; i < m; ++i) {
    if (i == r) continue;
    const Vec3 ai = anc[i] - ar;
    const double d = rho[i] - rho[r];
    double rhs = ai.squaredNorm() - d * d;
    if constexpr (D == 2) rhs -= 2.0 * ai.z() * hz;
    // The equation's noise is about 2 R_i (n_i - n_r); R_i is unknown here, so only the sigmas weigh.
    const double w = 1.0 / (sig[i] * sig[i] + sig[r] * sig[r]);
    VecA row;
    row.template head<D>() = 2.0 * ai.template head<D>();
    row(D) = 2.0 * d;
    n_full.noalias() += w * row * row.transpose();
    t_full += (w * rhs) * row;
    const VecP rp = row.template head<D>();
    n_pos.noalias() += w * rp * rp.transpose();
    t_u += (w * rhs) * rp;
    t_v += (-2.0 * w * d) * rp;
  }
  const auto to_pos = [&](const VecP& pp) {
    Vec3 p;
    if constexpr (D == 2) {
      p = Vec3(ar.x() + pp(0), ar.y() + pp(1), height);
    } else {
      p = ar + pp;
    }
    return p;
  };
  Vec3 cand[3];
  int count = 0;
  if (m - 1 >= D + 1) {
    const Eigen::LDLT<MatA> ldlt(n_full);
    if (ldlt.info() == Eigen::Success && ldlt.rcond() > kMinRcond) {
      const VecA sol = ldlt.solve(t_full);
      if (sol.allFinite()) cand[count++] = to_pos(sol.template head<D>());
    }
  }
  const Eigen::LDLT<MatP> ldlt(n_pos);
  if (ldlt.info() == Eigen::Success && ldlt.rcond() > kMinRcond) {
    // p' = u + v R_r; impose R_r^2 = |p'|^2 (+ hz^2 in 2D): a quadratic qa R^2 + qb R + qc = 0.
    const VecP u = ldlt.solve(t_u);
    const VecP v = ldlt.solve(t_v);
    const double qa = v.squaredNorm() - 1.0;
    const double qb = 2.0 * u.dot(v);
    const double qc = u.squaredNorm() + (D == 2 ? hz * hz : 0.0);
    double roots[2];
    int nr = 0;
    if (std::abs(qa) < 1e-12) {
      if (std::abs(qb) > 1e-12) roots[nr++] = -qc / qb;
    } else {
      const double disc = qb * qb - 4.0 * qa * qc;
      if (disc < 0.0) {
        roots[nr++] = -qb / (2.0 * qa);  // noise pushed the roots complex: take the vertex
      } else {
        const double sq = std::sqrt(disc);
        roots[nr++] = (-qb + sq) / (2.0 * qa);
        roots[nr++] = (-qb - sq) / (2.0 * qa);
      }
    }
    for (int k = 0; k < nr; ++k) {
      if (std::isfinite(roots[k]) && roots[k] >= -1e-6) {
        cand[count++] = to_pos(u + v * std::max(0.0, roots[k]));
      }
    }
  }
  if (count == 0) return false;
  // The arrival cost with b profiled out picks the candidate; ties (an exactly determined set, both
  // roots fitting) go to the one nearer the anchors' centroid, where tags usually are.
  Vec3 centroid = Vec3::Zero();
  for (int i = 0; i < m; ++i) centroid += anc[i];
  centroid /= static_cast<double>(m);
  double best_cost = kInf;
  double best_dist = kInf;
  int best = -1;
  for (int k = 0; k < count; ++k) {
    double sw = 0.0;
    double swe = 0.0;
    double swe2 = 0.0;
    for (int i = 0; i < m; ++i) {
      const double w = 1.0 / (sig[i] * sig[i]);
      const double e = rho[i] - (cand[k] - anc[i]).norm();
      sw += w;
      swe += w * e;
      swe2 += w * e * e;
    }
    const double cost = swe2 - swe * swe / sw;
    const double dist = (cand[k] - centroid).template head<D>().norm();
    const bool tie = std::abs(cost - best_cost) <= 1e-9 * (1.0 + best_cost);
    if (!std::isfinite(cost)) continue;
    if (best < 0 || (tie ? dist < best_dist : cost < best_cost)) {
      best = k;
      best_cost = cost;
      best_dist = dist;
    }
  }
  if (best < 0) return false;
  *out = cand[best];
  return true;
}

// Arrivals: rho_i = c (toa_i - toa_earliest) = |p - a_i| + b + n_i; parameters (p, b).
template <int D>
struct ArrivalModel {
  static constexpr int kDim = D;
  static constexpr int kParams = D + 1;
  static constexpr int kMinObs = D + 1;
  static constexpr bool kDelayOnly = true;  // NLOS can only make an arrival late
  using Params = Eigen::Matrix<double, kParams, 1>;

  const ArrivalObservation* obs = nullptr;
  int n = 0;
  double height = 0.0;
  double rho[kMax] = {};

  int size() const { return n; }
  double sigma(int i) const { return obs[i].sigma; }
  Vec3 Position(const Params& x) const {
    if constexpr (D == 2) {
      return Vec3(x(0), x(1), height);
    } else {
      return x.template head<3>();
    }
  }
  double Residual(int i, const Params& x, Params* jac) const {
    if (jac == nullptr) return TdoaArrivalResidual(obs[i].anchor, rho[i], Position(x), x(D), nullptr);
    Eigen::Vector4d j4;
    const double r = TdoaArrivalResidual(obs[i].anchor, rho[i], Position(x), x(D), &j4);
    jac->template head<D>() = j4.template head<D>();
    (*jac)(D) = 1.0;
    return r;
  }
  // (p, b) with b the weighted mean of rho_i - |p - a_i| over `used`: the best b for that p.
  Params FromPosition(const Vec3& p, Mask used) const {
    double sw = 0.0;
    double swe = 0.0;
    for (int i = 0; i < n; ++i) {
      if (!Has(used, i)) continue;
      const double w = 1.0 / (sigma(i) * sigma(i));
      sw += w;
      swe += w * (rho[i] - (p - obs[i].anchor).norm());
    }
    Params x;
    x.template head<D>() = p.template head<D>();
    x(D) = sw > 0.0 ? swe / sw : 0.0;
    return x;
  }
  bool Start(Mask used, Params* x) const {
    Vec3 anc[kMax];
    double r[kMax];
    double s[kMax];
    int m = 0;
    for (int i = 0; i < n; ++i) {
      if (!Has(used, i)) continue;
      anc[m] = obs[i].anchor;
      r[m] = rho[i];
      s[m] = obs[i].sigma;
      ++m;
    }
    Vec3 p;
    if (!LinearStart<D>(anc, r, s, m, height, &p)) return false;
    *x = FromPosition(p, used);
    return true;
  }
  int Anchors(Mask used, Vec3* out) const {
    int m = 0;
    for (int i = 0; i < n; ++i) {
      if (Has(used, i)) out[m++] = obs[i].anchor;
    }
    return m;
  }
};

// Pairs: dd_k = |p - b_k| - |p - a_k| + n_k; parameters p.
template <int D>
struct PairModel {
  static constexpr int kDim = D;
  static constexpr int kParams = D;
  static constexpr int kMinObs = D;
  static constexpr bool kDelayOnly = false;  // NLOS on a raises dd, on b lowers it
  using Params = Eigen::Matrix<double, kParams, 1>;

  const PairObservation* obs = nullptr;
  int n = 0;
  double height = 0.0;

  int size() const { return n; }
  double sigma(int i) const { return obs[i].sigma; }
  Vec3 Position(const Params& x) const {
    if constexpr (D == 2) {
      return Vec3(x(0), x(1), height);
    } else {
      return x;
    }
  }
  double Residual(int i, const Params& x, Params* jac) const {
    if (jac == nullptr) return TdoaPairResidual(obs[i], Position(x), nullptr);
    Vec3 j3;
    const double r = TdoaPairResidual(obs[i], Position(x), &j3);
    *jac = j3.template head<D>();
    return r;
  }
  Params FromPosition(const Vec3& p, Mask /*used*/) const { return p.template head<D>(); }
  // Chains the pairs into pseudo-arrivals (rho_b = rho_a + dd) over the largest connected set of
  // anchors, then the arrivals' linear start.
  bool Start(Mask used, Params* x) const {
    Vec3 node[2 * kMax];
    int na[kMax];
    int nb[kMax];
    int nodes = 0;
    const auto node_of = [&](const Vec3& a) {
      for (int j = 0; j < nodes; ++j) {
        if (node[j] == a) return j;
      }
      node[nodes] = a;
      return nodes++;
    };
    for (int k = 0; k < n; ++k) {
      if (!Has(used, k)) continue;
      na[k] = node_of(obs[k].a);
      nb[k] = node_of(obs[k].b);
    }
    int comp[2 * kMax];
    double rho[2 * kMax];
    std::fill(comp, comp + nodes, -1);
    int best_comp = -1;
    int best_size = 0;
    for (int s = 0, c = 0; s < nodes; ++s) {
      if (comp[s] >= 0) continue;
      comp[s] = c;
      rho[s] = 0.0;
      int size = 1;
      for (bool grew = true; grew;) {
        grew = false;
        for (int k = 0; k < n; ++k) {
          if (!Has(used, k)) continue;
          if (comp[na[k]] == c && comp[nb[k]] < 0) {
            comp[nb[k]] = c;
            rho[nb[k]] = rho[na[k]] + obs[k].dd;
            ++size;
            grew = true;
          } else if (comp[nb[k]] == c && comp[na[k]] < 0) {
            comp[na[k]] = c;
            rho[na[k]] = rho[nb[k]] - obs[k].dd;
            ++size;
            grew = true;
          }
        }
      }
      if (size > best_size) {
        best_size = size;
        best_comp = c;
      }
      ++c;
    }
    Vec3 anc[2 * kMax];
    double r[2 * kMax];
    double sg[2 * kMax];
    int m = 0;
    for (int j = 0; j < nodes; ++j) {
      if (comp[j] != best_comp) continue;
      anc[m] = node[j];
      r[m] = rho[j];
      sg[m] = 1.0;
      ++m;
    }
    Vec3 p;
    if (!LinearStart<D>(anc, r, sg, m, height, &p)) return false;
    *x = FromPosition(p, used);
    return true;
  }
  // Up to 2 n entries; duplicates do not matter to the bounding box the callers take.
  int Anchors(Mask used, Vec3* out) const {
    int m = 0;
    for (int k = 0; k < n; ++k) {
      if (!Has(used, k)) continue;
      out[m++] = obs[k].a;
      out[m++] = obs[k].b;
    }
    return m;
  }
};

template <class M>
struct FitResult {
  typename M::Params x = M::Params::Zero();
  Eigen::Matrix<double, M::kParams, M::kParams> info =
      Eigen::Matrix<double, M::kParams, M::kParams>::Zero();  // J^T W J at x
  double cost = kInf;
  int iterations = 0;
  bool converged = false;
};

// Robust cost at x over `used`, with the normal equations H = J^T W J and g = J^T W r.
template <class M>
double Evaluate(const M& m, Mask used, const typename M::Params& x, const SolverOptions& o,
                Eigen::Matrix<double, M::kParams, M::kParams>* h, typename M::Params* g) {
  h->setZero();
  g->setZero();
  double cost = 0.0;
  typename M::Params j;
  for (int i = 0; i < m.size(); ++i) {
    if (!Has(used, i)) continue;
    const double r = m.Residual(i, x, &j);
    const double s = m.sigma(i);
    double c = 0.0;
    double w = 0.0;
    Loss(o, (r * r) / (s * s), &c, &w);
    cost += c;
    const double ws = w / (s * s);
    h->noalias() += ws * j * j.transpose();
    *g += (ws * r) * j;
  }
  return cost;
}

// Levenberg-Marquardt (Marquardt's diagonal scaling) from x0; IRLS weights are refreshed at every
// accepted point, and steps are judged on the robust cost.
template <class M>
FitResult<M> Refine(const M& m, Mask used, const typename M::Params& x0, const SolverOptions& o) {
  using Mat = Eigen::Matrix<double, M::kParams, M::kParams>;
  FitResult<M> f;
  typename M::Params x = x0;
  Mat h;
  typename M::Params g;
  double cost = Evaluate(m, used, x, o, &h, &g);
  double lambda = 1e-4;
  const int max_it = std::max(1, o.max_iterations);
  for (int it = 0; it < max_it; ++it) {
    ++f.iterations;
    Mat a = h;
    a.diagonal() *= 1.0 + lambda;
    a.diagonal().array() += 1e-12;  // keeps a zero column (an unseen direction) from NaN
    const typename M::Params dx = a.ldlt().solve(g);
    if (!dx.allFinite()) break;
    const typename M::Params xn = x + dx;
    Mat hn;
    typename M::Params gn;
    const double cn = Evaluate(m, used, xn, o, &hn, &gn);
    const bool small = dx.template head<M::kDim>().norm() < o.step_tolerance;
    if (cn <= cost || small) {
      x = xn;
      h = hn;
      g = gn;
      cost = cn;
      lambda = std::max(lambda * 0.1, 1e-10);
      if (small) {
        f.converged = true;
        break;
      }
    } else {
      lambda *= 10.0;
      if (lambda > 1e8) {
        // No descent even along the gradient: x is a minimum to rounding.
        f.converged = true;
        break;
      }
    }
  }
  f.x = x;
  f.info = h;
  f.cost = cost;
  return f;
}

template <class M>
bool FitSubset(const M& m, Mask used, const SolverOptions& o, const Vec3* initial,
               FitResult<M>* out) {
  typename M::Params x0;
  if (initial != nullptr) {
    x0 = m.FromPosition(*initial, used);
  } else if (!m.Start(used, &x0)) {
    return false;
  }
  *out = Refine(m, used, x0, o);
  if (!out->x.allFinite() || !std::isfinite(out->cost)) return false;
  // A subset whose geometry leaves the fix undetermined is no candidate.
  const Eigen::LDLT<Eigen::Matrix<double, M::kParams, M::kParams>> ldlt(out->info);
  return ldlt.info() == Eigen::Success && ldlt.rcond() > kMinRcond;
}

// Every used observation's standardised residual r_i / (sigma_i sqrt(1 - h_ii)) within `thr`, h_ii
// the fit's leverage of it (a fit pulls towards each observation, shrinking its own residual by
// 1 - h_ii, so the raw residual would hide a bias of a few sigmas); for arrivals, no dropped one
// earlier than -thr sigmas. `chi2` gets the sum of the used ones' squared normalised residuals.
template <class M>
bool Consistent(const M& m, Mask used, const FitResult<M>& f, double thr, double* chi2) {
  const Eigen::LDLT<Eigen::Matrix<double, M::kParams, M::kParams>> ldlt(f.info);
  double sum = 0.0;
  bool ok = true;
  typename M::Params j;
  for (int i = 0; i < m.size(); ++i) {
    const double s = m.sigma(i);
    const double u = m.Residual(i, f.x, &j) / s;
    if (Has(used, i)) {
      sum += u * u;
      const double h = j.dot(ldlt.solve(j)) / (s * s);
      const double shrink = std::sqrt(std::max(1.0 - h, 1e-2));
      if (std::abs(u) > thr * shrink) ok = false;
    } else if (M::kDelayOnly && u < -thr) {
      ok = false;
    }
  }
  *chi2 = sum;
  return ok;
}

// SplitMix64: a small, seeded, allocation-free random stream for RANSAC.
struct Rng {
  std::uint64_t state;
  std::uint64_t Next() {
    std::uint64_t z = (state += 0x9E3779B97F4A7C15ull);
    z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
    z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
    return z ^ (z >> 31);
  }
  int Below(int n) { return static_cast<int>(Next() % static_cast<std::uint64_t>(n)); }
};

// RANSAC over samples of kMinObs + 1 observations (one redundant, so a sample can be checked), the
// consensus refitted until it settles. Returns false without a consensus of at least `min_keep`.
template <class M>
bool Ransac(const M& m, int min_keep, const SolverOptions& o, Mask* out_used, FitResult<M>* out) {
  const int n = m.size();
  const int s = M::kMinObs + 1;
  if (n <= s) return false;
  Rng rng{o.seed ^ (0xD1B54A32D192ED03ull * static_cast<std::uint64_t>(n))};
  int idx[kMax];
  Mask best_mask = 0;
  int best_count = 0;
  double best_chi2 = kInf;
  int iterations = kRansacMaxIterations;
  for (int it = 0; it < iterations; ++it) {
    for (int i = 0; i < n; ++i) idx[i] = i;
    Mask sample = 0;
    for (int k = 0; k < s; ++k) {  // partial Fisher-Yates
      const int j = k + rng.Below(n - k);
      std::swap(idx[k], idx[j]);
      sample |= Mask{1} << idx[k];
    }
    FitResult<M> f;
    if (!FitSubset(m, sample, o, nullptr, &f)) continue;
    Mask inliers = 0;
    double chi2 = 0.0;
    bool early = false;
    for (int i = 0; i < n; ++i) {
      const double u = m.Residual(i, f.x, nullptr) / m.sigma(i);
      if (std::abs(u) <= o.outlier_sigma) {
        inliers |= Mask{1} << i;
        chi2 += u * u;
      } else if (M::kDelayOnly && u < -o.outlier_sigma) {
        early = true;  // an arrival before the hypothesis allows: the sample holds a delayed one
      }
    }
    if (early || (inliers & sample) != sample) continue;
    const int count = Bits(inliers);
    if (count > best_count || (count == best_count && chi2 < best_chi2)) {
      best_count = count;
      best_chi2 = chi2;
      best_mask = inliers;
      // Enough samples for a 99 % chance of one all-inlier draw (without replacement) at the
      // current inlier count.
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
  if (best_count < min_keep) return false;
  FitResult<M> f;
  for (int rep = 0; rep < 3; ++rep) {
    if (!FitSubset(m, best_mask, o, nullptr, &f)) return false;
    Mask inliers = 0;
    for (int i = 0; i < n; ++i) {
      const double u = m.Residual(i, f.x, nullptr) / m.sigma(i);
      if (std::abs(u) <= o.outlier_sigma) inliers |= Mask{1} << i;
    }
    if (inliers == best_mask || Bits(inliers) < min_keep) break;
    best_mask = inliers;
  }
  *out_used = best_mask;
  *out = f;
  return true;
}

// The Solution of a fit on `used`: covariance, residual RMS, coverage and degeneracy checks.
template <class M>
Solution Finish(const M& m, Mask used, const FitResult<M>& f, const SolverOptions& o) {
  using Mat = Eigen::Matrix<double, M::kParams, M::kParams>;
  constexpr int D = M::kDim;
  Solution s;
  s.pos = m.Position(f.x);
  s.used = Bits(used);
  s.rejected = AllMask(m.size()) & ~used;
  s.iterations = f.iterations;
  double sum_sq = 0.0;
  for (int i = 0; i < m.size(); ++i) {
    if (!Has(used, i)) continue;
    const double r = m.Residual(i, f.x, nullptr);
    sum_sq += r * r;
  }
  s.residual_rms = s.used > 0 ? std::sqrt(sum_sq / s.used) : 0.0;
  const Eigen::LDLT<Mat> ldlt(f.info);
  const Mat cov = ldlt.solve(Mat::Identity());
  const auto pos_cov = cov.template topLeftCorner<D, D>();
  bool degenerate = ldlt.info() != Eigen::Success || ldlt.rcond() < kMinRcond || !cov.allFinite() ||
                    !s.pos.allFinite();
  for (int k = 0; k < D && !degenerate; ++k) {
    if (!(pos_cov(k, k) > 0.0) || pos_cov(k, k) > kMaxVariance) degenerate = true;
  }
  if (degenerate) {
    s.status = SolveStatus::kDegenerateGeometry;
    s.cov.setZero();
    if (!s.pos.allFinite()) s.pos.setZero();
    return s;
  }
  s.cov.setZero();
  s.cov.template topLeftCorner<D, D>() = pos_cov;
  s.status = f.converged ? SolveStatus::kOk : SolveStatus::kNotConverged;
  if (s.status == SolveStatus::kOk && o.coverage_margin > 0.0) {
    // The anchors' bounding box (a superset of their hull) grown by the margin.
    Vec3 anc[2 * kMax];
    const int na = m.Anchors(used, anc);
    if (na == 0) return s;
    Vec3 lo = anc[0];
    Vec3 hi = anc[0];
    for (int i = 1; i < na; ++i) {
      lo = lo.cwiseMin(anc[i]);
      hi = hi.cwiseMax(anc[i]);
    }
    for (int k = 0; k < D; ++k) {
      if (s.pos(k) < lo(k) - o.coverage_margin || s.pos(k) > hi(k) + o.coverage_margin) {
        s.status = SolveStatus::kOutsideCoverage;
      }
    }
  }
  return s;
}

Solution Failed(SolveStatus status) {
  Solution s;
  s.status = status;
  return s;
}

// The generic solve with outlier rejection (see tdoa_solver.h for the consistency rule).
template <class M>
Solution Solve(const M& m, const SolverOptions& o, const Vec3* initial) {
  const int n = m.size();
  const Mask all = AllMask(n);
  if (n < M::kMinObs) return Failed(SolveStatus::kTooFewAnchors);
  FitResult<M> full;
  const bool full_ok = FitSubset(m, all, o, initial, &full);
  const int min_keep = M::kMinObs + 1;
  int k_max = n - min_keep;
  if (o.max_rejected >= 0) k_max = std::min(k_max, o.max_rejected);
  double chi2 = 0.0;
  if (o.rejection == OutlierRejection::kNone || k_max <= 0 ||
      (full_ok && Consistent(m, all, full, o.outlier_sigma, &chi2))) {
    return full_ok ? Finish(m, all, full, o) : Failed(SolveStatus::kDegenerateGeometry);
  }

  // The search fits stop early (a millimetre decides no consistency test); the chosen one is then
  // polished with the caller's options.
  SolverOptions search = o;
  search.max_iterations = std::min(o.max_iterations, 6);
  search.step_tolerance = std::max(o.step_tolerance, 1e-4);
  const auto finish = [&](Mask used, const FitResult<M>& f) {
    FitResult<M> g = Refine(m, used, f.x, o);
    g.iterations += f.iterations;
    return Finish(m, used, g, o);
  };
  bool use_ransac = o.rejection == OutlierRejection::kRansac;
  const long budget =
      o.rejection == OutlierRejection::kEnumerate ? kEnumerateBudget : kAutoEnumerateBudget;
  // Fallback when nothing is consistent: the lowest-chi2 fit of the deepest level tried.
  Mask fallback_used = all;
  FitResult<M> fallback = full;
  bool have_fallback = full_ok;
  if (!use_ransac) {
    long fits = 1;
    for (int k = 1; k <= k_max; ++k) {
      if (fits + Choose(n, k) > budget) {
        use_ransac = o.rejection == OutlierRejection::kAuto;
        break;
      }
      fits += Choose(n, k);
      int drop[kMax];
      for (int j = 0; j < k; ++j) drop[j] = j;
      Mask best_used = 0;
      FitResult<M> best;
      double best_chi2 = kInf;
      Mask level_used = 0;
      FitResult<M> level_best;
      double level_chi2 = kInf;
      for (;;) {
        Mask used = all;
        for (int j = 0; j < k; ++j) used &= ~(Mask{1} << drop[j]);
        FitResult<M> f;
        if (FitSubset(m, used, search, initial, &f)) {
          double c2 = 0.0;
          const bool ok = Consistent(m, used, f, o.outlier_sigma, &c2);
          if (ok && c2 < best_chi2) {
            best_chi2 = c2;
            best = f;
            best_used = used;
          }
          if (c2 < level_chi2) {
            level_chi2 = c2;
            level_best = f;
            level_used = used;
          }
        }
        // Next combination of k indices out of n, in lexicographic order.
        int j = k - 1;
        while (j >= 0 && drop[j] == n - k + j) --j;
        if (j < 0) break;
        ++drop[j];
        for (int t = j + 1; t < k; ++t) drop[t] = drop[t - 1] + 1;
      }
      if (best_used != 0) return finish(best_used, best);
      if (level_used != 0) {
        fallback = level_best;
        fallback_used = level_used;
        have_fallback = true;
      }
    }
  }
  if (use_ransac) {
    Mask used = 0;
    FitResult<M> f;
    const int keep = std::max(min_keep, n - std::max(k_max, 0));
    if (Ransac(m, keep, search, &used, &f)) {
      double c2 = 0.0;
      if (Consistent(m, used, f, o.outlier_sigma, &c2) || !have_fallback) {
        return finish(used, f);
      }
      fallback = f;
      fallback_used = used;
    }
  }
  if (!have_fallback) return Failed(SolveStatus::kDegenerateGeometry);
  return finish(fallback_used, fallback);
}

bool ValidVec(const Vec3& v) { return v.allFinite(); }
bool ValidSigma(double s) { return std::isfinite(s) && s > 0.0; }

template <int D>
Solution SolveArrivals(const ArrivalObservation* obs, int n, double height,
                       const SolverOptions& options, const Vec3* initial) {
  if (n < 0 || n > kMax || (n > 0 && obs == nullptr) || !std::isfinite(height)) {
    return Failed(SolveStatus::kInvalidInput);
  }
  if (initial != nullptr && !ValidVec(*initial)) return Failed(SolveStatus::kInvalidInput);
  ArrivalModel<D> m;
  m.obs = obs;
  m.n = n;
  m.height = height;
  double t_ref = kInf;
  for (int i = 0; i < n; ++i) {
    if (!ValidVec(obs[i].anchor) || !std::isfinite(obs[i].toa) || !ValidSigma(obs[i].sigma)) {
      return Failed(SolveStatus::kInvalidInput);
    }
    t_ref = std::min(t_ref, obs[i].toa);
  }
  for (int i = 0; i < n; ++i) m.rho[i] = kSpeedOfLight * (obs[i].toa - t_ref);
  return Solve(m, options, initial);
}

template <int D>
Solution SolvePairs(const PairObservation* obs, int n, double height, const SolverOptions& options,
                    const Vec3* initial) {
  if (n < 0 || n > kMax || (n > 0 && obs == nullptr) || !std::isfinite(height)) {
    return Failed(SolveStatus::kInvalidInput);
  }
  if (initial != nullptr && !ValidVec(*initial)) return Failed(SolveStatus::kInvalidInput);
  for (int i = 0; i < n; ++i) {
    if (!ValidVec(obs[i].a) || !ValidVec(obs[i].b) || !std::isfinite(obs[i].dd) ||
        !ValidSigma(obs[i].sigma)) {
      return Failed(SolveStatus::kInvalidInput);
    }
  }
  PairModel<D> m;
  m.obs = obs;
  m.n = n;
  m.height = height;
  return Solve(m, options, initial);
}

}  // namespace

double TdoaArrivalResidual(const Vec3& anchor, double rho, const Vec3& p, double b,
                           Eigen::Vector4d* jac) {
  double dist = 0.0;
  const Vec3 u = UnitFrom(anchor, p, &dist);
  if (jac != nullptr) *jac << u, 1.0;
  return rho - (dist + b);
}

double TdoaPairResidual(const PairObservation& obs, const Vec3& p, Vec3* jac) {
  double da = 0.0;
  double db = 0.0;
  const Vec3 ua = UnitFrom(obs.a, p, &da);
  const Vec3 ub = UnitFrom(obs.b, p, &db);
  if (jac != nullptr) *jac = ub - ua;
  return obs.dd - (db - da);
}

Solution SolveTdoaArrivals2D(const ArrivalObservation* obs, int n, double height,
                             const SolverOptions& options, const Vec3* initial) {
  return SolveArrivals<2>(obs, n, height, options, initial);
}

Solution SolveTdoaArrivals3D(const ArrivalObservation* obs, int n, const SolverOptions& options,
                             const Vec3* initial) {
  return SolveArrivals<3>(obs, n, 0.0, options, initial);
}

Solution SolveTdoaPairs2D(const PairObservation* obs, int n, double height,
                          const SolverOptions& options, const Vec3* initial) {
  return SolvePairs<2>(obs, n, height, options, initial);
}

Solution SolveTdoaPairs3D(const PairObservation* obs, int n, const SolverOptions& options,
                          const Vec3* initial) {
  return SolvePairs<3>(obs, n, 0.0, options, initial);
}

}  // namespace rtls::core
