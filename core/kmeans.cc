#include "core/kmeans.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <random>

namespace rtls::core {
namespace {

// Uniform in [0, 1) from the engine's 64 raw bits (53 of them), the same on every standard library.
double Uniform(std::mt19937_64* rng) { return static_cast<double>((*rng)() >> 11) * 0x1.0p-53; }

int Nearest(const std::vector<Vec2>& centres, const Vec2& p, double* dist_sq) {
  int best = 0;
  double best_d = std::numeric_limits<double>::infinity();
  for (std::size_t c = 0; c < centres.size(); ++c) {
    const double d = (centres[c] - p).squaredNorm();
    if (d < best_d) {
      best_d = d;
      best = static_cast<int>(c);
    }
  }
  if (dist_sq != nullptr) *dist_sq = best_d;
  return best;
}

}  // namespace

KMeansResult KMeans(const std::vector<Vec2>& points, int k, const KMeansOptions& options) {
  KMeansResult res;
  const std::size_t n = points.size();
  if (k < 1 || static_cast<std::size_t>(k) > n) return res;
  for (const Vec2& p : points) {
    if (!p.allFinite()) return res;
  }
  std::mt19937_64 rng(options.seed);

  // k-means++: the first centre uniformly, each next with probability proportional to the squared
  // distance to the nearest centre so far.
  res.centres.push_back(points[static_cast<std::size_t>(Uniform(&rng) * static_cast<double>(n))]);
  std::vector<double> d2(n);
  while (static_cast<int>(res.centres.size()) < k) {
    double total = 0.0;
    for (std::size_t i = 0; i < n; ++i) {
      Nearest(res.centres, points[i], &d2[i]);
      total += d2[i];
    }
    std::size_t pick = 0;
    if (total > 0.0) {
      double u = Uniform(&rng) * total;
      for (pick = 0; pick + 1 < n; ++pick) {
        u -= d2[pick];
        if (u < 0.0 && d2[pick] > 0.0) break;
      }
    } else {
      pick = static_cast<std::size_t>(Uniform(&rng) * static_cast<double>(n));  // all points equal
    }
    res.centres.push_back(points[pick]);
  }

  res.assignment.assign(n, 0);
  const std::size_t kk = static_cast<std::size_t>(k);
  for (res.iterations = 1; res.iterations <= options.max_iterations; ++res.iterations) {
    for (std::size_t i = 0; i < n; ++i)
      res.assignment[i] = Nearest(res.centres, points[i], nullptr);
    std::vector<Vec2> sum(kk, Vec2::Zero());
    std::vector<int> count(kk, 0);
    for (std::size_t i = 0; i < n; ++i) {
      const auto c = static_cast<std::size_t>(res.assignment[i]);
      sum[c] += points[i];
      ++count[c];
    }
    double moved = 0.0;
    for (std::size_t c = 0; c < kk; ++c) {
      if (count[c] == 0) {
        // An empty cluster takes the point farthest from its centre, so k centres stay in use.
        std::size_t far = 0;
        double far_d = -1.0;
        for (std::size_t i = 0; i < n; ++i) {
          const double d =
              (points[i] - res.centres[static_cast<std::size_t>(res.assignment[i])]).squaredNorm();
          if (d > far_d) {
            far_d = d;
            far = i;
          }
        }
        moved = std::max(moved, (points[far] - res.centres[c]).norm());
        res.centres[c] = points[far];
        res.assignment[far] = static_cast<int>(c);
        continue;
      }
      const Vec2 next = sum[c] / static_cast<double>(count[c]);
      moved = std::max(moved, (next - res.centres[c]).norm());
      res.centres[c] = next;
    }
    if (moved <= options.tolerance) {
      res.converged = true;
      break;
    }
  }
  if (res.iterations > options.max_iterations) res.iterations = options.max_iterations;
  res.sizes.assign(kk, 0);
  res.inertia = 0.0;
  for (std::size_t i = 0; i < n; ++i) {
    double d = 0.0;
    res.assignment[i] = Nearest(res.centres, points[i], &d);
    ++res.sizes[static_cast<std::size_t>(res.assignment[i])];
    res.inertia += d;
  }
  res.ok = true;
  return res;
}

}  // namespace rtls::core
