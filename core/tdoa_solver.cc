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

#include "core/robust_estimator.h"

namespace rtls::core {
namespace {

constexpr int kMax = kMaxAnchorsPerEpoch;
using Mask = std::uint32_t;

constexpr double kInf = std::numeric_limits<double>::infinity();
// Reciprocal condition number below which normal equations count as singular.
constexpr double kMinRcond = 1e-12;
// m^2: a position variance beyond (1 km)^2 means the geometry does not determine the fix.
constexpr double kMaxVariance = 1e6;
using robust::AllMask;
using robust::Bits;
using robust::Has;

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
// earliest one, r. With a'_i = a_i - a_r, d_i = rho_i - rho_r:  2 a'_i . p' + 2 d_i R_r = |a'_i|^2
// - d_i^2, p' = p - a_r; in 2D the known z part 2 a'_iz (h - z_r) moves to the right. Returns false
// when the anchors cannot determine p (collinear in 2D, coplanar in 3D, too few).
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
    // The equation's noise is about 2 R_i (n_i - n_r); R_i is unknown here, so only the sigmas
    // weigh.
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
  static constexpr bool kDelayOnly = true;    // NLOS can only make an arrival late
  static constexpr bool kCorrelated = false;  // one arrival, one noise: diagonal weights
  using Params = Eigen::Matrix<double, kParams, 1>;

  const ArrivalObservation* obs = nullptr;
  int n = 0;
  double height = 0.0;
  double rho[kMax] = {};

  int size() const { return n; }
  double sigma(int i) const { return obs[i].sigma; }
  // Sum of the used observations' squared normalised residuals at x.
  double Chi2(Mask used, const Params& x) const {
    double c = 0.0;
    for (int i = 0; i < n; ++i) {
      if (!Has(used, i)) continue;
      const double u = Residual(i, x, nullptr) / sigma(i);
      c += u * u;
    }
    return c;
  }
  Vec3 Position(const Params& x) const {
    if constexpr (D == 2) {
      return Vec3(x(0), x(1), height);
    } else {
      return x.template head<3>();
    }
  }
  double Residual(int i, const Params& x, Params* jac) const {
    if (jac == nullptr)
      return TdoaArrivalResidual(obs[i].anchor, rho[i], Position(x), x(D), nullptr);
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
  static constexpr bool kCorrelated = true;
  using Params = Eigen::Matrix<double, kParams, 1>;
  using MatN = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, 0, kMax, kMax>;
  using VecN = Eigen::Matrix<double, Eigen::Dynamic, 1, 0, kMax, 1>;
  using MatJ = Eigen::Matrix<double, Eigen::Dynamic, D, 0, kMax, D>;

  const PairObservation* obs = nullptr;
  int n = 0;
  double height = 0.0;
  bool correlated = false;  // some pairs share an anchor: cov is not diagonal
  MatN cov;                 // n x n covariance of the pairs (see SetCovariance)

  int size() const { return n; }
  double sigma(int i) const { return obs[i].sigma; }

  // The pairs' covariance from the anchors they name: dd_k = R_b - R_a + n_b - n_a, so with D the
  // pair-anchor incidence matrix (+1 at b, -1 at a) and V the anchors' variances, C = D V D^T (a
  // common reference with equal sigmas: sigma^2 (I + 1 1^T)). Only the pairs' sigmas are given:
  // each anchor gets the mean of s_k^2 / 2 over its pairs, and C is rescaled so that its diagonal
  // is exactly s_k^2. Anchors are matched by exact position. A cycle of pairs makes C singular:
  // 1e-4 of each variance is added to the diagonal.
  void SetCovariance() {
    Vec3 node[2 * kMax];
    int na[kMax];
    int nb[kMax];
    double sum[2 * kMax] = {};
    int count[2 * kMax] = {};
    int nodes = 0;
    const auto node_of = [&](const Vec3& a) {
      for (int j = 0; j < nodes; ++j) {
        if (node[j] == a) return j;
      }
      node[nodes] = a;
      return nodes++;
    };
    for (int k = 0; k < n; ++k) {
      na[k] = node_of(obs[k].a);
      nb[k] = node_of(obs[k].b);
      const double half = 0.5 * obs[k].sigma * obs[k].sigma;
      sum[na[k]] += half;
      sum[nb[k]] += half;
      ++count[na[k]];
      ++count[nb[k]];
    }
    cov.setZero(n, n);
    correlated = false;
    for (int k = 0; k < n; ++k) {
      for (int l = 0; l < n; ++l) {
        double c = 0.0;
        const auto var = [&](int j) { return sum[j] / count[j]; };
        if (na[k] == na[l]) c += var(na[k]);
        if (nb[k] == nb[l]) c += var(nb[k]);
        if (na[k] == nb[l]) c -= var(na[k]);
        if (nb[k] == na[l]) c -= var(nb[k]);
        cov(k, l) = c;
        if (k != l && c != 0.0) correlated = true;
      }
    }
    VecN scale(n);
    for (int k = 0; k < n; ++k) scale(k) = obs[k].sigma / std::sqrt(cov(k, k));
    for (int k = 0; k < n; ++k) {
      for (int l = 0; l < n; ++l) cov(k, l) *= scale(k) * scale(l);
      cov(k, k) *= 1.0 + 1e-4;
    }
  }

  // The used pairs' covariance, factored (false when it is not positive definite).
  bool Factor(Mask used, int* idx, int* m, Eigen::LLT<MatN>* llt) const {
    int k = 0;
    for (int i = 0; i < n; ++i) {
      if (Has(used, i)) idx[k++] = i;
    }
    MatN c(k, k);
    for (int a = 0; a < k; ++a) {
      for (int b = 0; b < k; ++b) c(a, b) = cov(idx[a], idx[b]);
    }
    llt->compute(c);
    *m = k;
    return llt->info() == Eigen::Success;
  }

  // Whitened residuals of the used pairs: L^-1 r with C_used = L L^T; `jw` (optional) L^-1 J.
  bool Whiten(Mask used, const Params& x, VecN* rw, MatJ* jw) const {
    int idx[kMax];
    int m = 0;
    Eigen::LLT<MatN> llt;
    if (!Factor(used, idx, &m, &llt)) return false;
    VecN r(m);
    MatJ j(m, D);
    Params ji;
    for (int a = 0; a < m; ++a) {
      r(a) = Residual(idx[a], x, &ji);
      j.row(a) = ji.transpose();
    }
    *rw = llt.matrixL().solve(r);
    if (jw != nullptr) *jw = llt.matrixL().solve(j);
    return true;
  }

  // r^T C^-1 r over the used pairs (the independent sum where no pair shares an anchor).
  double Chi2(Mask used, const Params& x) const {
    if (correlated) {
      VecN rw;
      if (!Whiten(used, x, &rw, nullptr)) return kInf;
      return rw.squaredNorm();
    }
    double c = 0.0;
    for (int i = 0; i < n; ++i) {
      if (!Has(used, i)) continue;
      const double u = Residual(i, x, nullptr) / sigma(i);
      c += u * u;
    }
    return c;
  }

  // Robust cost and normal equations on the whitened residuals (the loss acts per whitened
  // component, the usual approximation for correlated observations).
  double Normal(Mask used, const Params& x, const SolverOptions& o, Eigen::Matrix<double, D, D>* h,
                Params* g) const {
    h->setZero();
    g->setZero();
    VecN rw;
    MatJ jw;
    if (!Whiten(used, x, &rw, &jw)) return kInf;
    double cost = 0.0;
    for (int a = 0; a < rw.size(); ++a) {
      double c = 0.0;
      double w = 0.0;
      Loss(o, rw(a) * rw(a), &c, &w);
      cost += c;
      const Params j = jw.row(a).transpose();
      h->noalias() += w * j * j.transpose();
      *g += (w * rw(a)) * j;
    }
    return cost;
  }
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
  Eigen::Matrix<double, M::kParams, M::kParams> cov =
      Eigen::Matrix<double, M::kParams, M::kParams>::Zero();  // info^-1 (set by the robust model)
  double cost = kInf;
  int iterations = 0;
  bool converged = false;
};

// Robust cost at x over `used`, with the normal equations H = J^T W J and g = J^T W r.
template <class M>
double Evaluate(const M& m, Mask used, const typename M::Params& x, const SolverOptions& o,
                Eigen::Matrix<double, M::kParams, M::kParams>* h, typename M::Params* g) {
  if constexpr (M::kCorrelated) {
    if (m.correlated) return m.Normal(used, x, o, h, g);
  }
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
  if (ldlt.info() != Eigen::Success || ldlt.rcond() <= kMinRcond) return false;
  out->cov = ldlt.solve(Eigen::Matrix<double, M::kParams, M::kParams>::Identity());
  return true;
}

// A TDOA model as the robust estimator sees it (core/robust_estimator.h).
template <class M>
struct RobustModel {
  using Fit = FitResult<M>;
  static constexpr int kUnknowns = M::kParams;
  static constexpr int kSample = M::kMinObs + 1;  // one redundant, so a sample can be checked
  static constexpr bool kDelayOnly = M::kDelayOnly;
  static constexpr double kSampleSlack = 1.0;  // samples are refined: the true gate
  static constexpr bool kLeverageGate = true;  // arrivals: 2 of 8 NLOS 1.558 vs 1.566 raw

  const M* m = nullptr;
  const SolverOptions* search = nullptr;  // coarse options for the search's fits
  const Vec3* initial = nullptr;

  int size() const { return m->size(); }
  bool Start(Mask used, Fit* f) const {
    if (initial != nullptr) {
      f->x = m->FromPosition(*initial, used);
      return true;
    }
    return m->Start(used, &f->x);
  }
  bool Refine(Mask used, bool /*search*/, Fit* f) const {
    *f = core::Refine(*m, used, f->x, *search);
    if (!f->x.allFinite() || !std::isfinite(f->cost)) return false;
    const Eigen::LDLT<Eigen::Matrix<double, M::kParams, M::kParams>> ldlt(f->info);
    if (ldlt.info() != Eigen::Success || ldlt.rcond() <= kMinRcond) return false;
    f->cov = ldlt.solve(Eigen::Matrix<double, M::kParams, M::kParams>::Identity());
    return true;
  }
  bool Hypothesis(Mask sample, Fit* f) const {
    return m->Start(sample, &f->x) && Refine(sample, true, f);
  }
  bool Spans(Mask used) const { return Bits(used) >= M::kMinObs; }
  double Normalised(int i, const Fit& f) const {
    return m->Residual(i, f.x, nullptr) / m->sigma(i);
  }
  double Chi2(Mask used, const Fit& f) const { return m->Chi2(used, f.x); }
  double Leverage(int i, Mask /*used*/, const Fit& f) const {
    typename M::Params j;
    m->Residual(i, f.x, &j);
    const double s = m->sigma(i);
    return j.dot(f.cov * j) / (s * s);
  }
};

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

// The generic solve with outlier rejection (core/robust_estimator.h decides what to keep).
template <class M>
Solution Solve(const M& m, const SolverOptions& o, const Vec3* initial) {
  const int n = m.size();
  const Mask all = AllMask(n);
  if (n < M::kMinObs) return Failed(SolveStatus::kTooFewAnchors);
  FitResult<M> full;
  const bool full_ok = FitSubset(m, all, o, initial, &full);
  const int min_keep = M::kMinObs + 1;
  // The search fits stop early (a millimetre decides no consistency test); the chosen one is then
  // polished with the caller's options.
  SolverOptions search = o;
  search.max_iterations = std::min(o.max_iterations, 6);
  search.step_tolerance = std::max(o.step_tolerance, 1e-4);
  RobustModel<M> rm;
  rm.m = &m;
  rm.search = &search;
  rm.initial = initial;
  if (o.rejection == OutlierRejection::kNone || robust::MaxDrop(n, min_keep, o) <= 0 ||
      (full_ok && robust::Consistent(rm, all, full, o))) {
    return full_ok ? Finish(m, all, full, o) : Failed(SolveStatus::kDegenerateGeometry);
  }
  // Evidence: the subset must beat the all-observation fit by more than a gate^2 per drop.
  const double all_score = full_ok ? robust::Score(rm, all, full, o) : robust::kInf;
  const robust::Choice<RobustModel<M>> c = robust::Search(rm, o, min_keep, all_score);
  Mask used = all;
  FitResult<M> f = full;
  if (c.found && (!full_ok || robust::Score(rm, c.used, c.fit, o) < all_score)) {
    used = c.used;
    f = c.fit;
  } else if (!full_ok) {
    return Failed(SolveStatus::kDegenerateGeometry);
  }
  FitResult<M> g = Refine(m, used, f.x, o);
  g.iterations += f.iterations;
  return Finish(m, used, g, o);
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
  m.SetCovariance();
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
