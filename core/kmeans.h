// K-means on 2D points, the second paper's static optimisation (its section 2.1): repeated fixes of
// k static targets are clustered and each cluster's centre is taken as the target's position.
// k-means++ seeding from a given seed (deterministic on every platform: the draws come from
// std::mt19937_64's raw output, not from a library distribution), then Lloyd iterations.
#pragma once

#include <cstdint>
#include <vector>

#include "core/types.h"

namespace rtls::core {

struct KMeansOptions {
  int max_iterations = 100;
  double tolerance = 1e-9;  // m: stop when no centre moves more than this
  std::uint64_t seed = 1;
};

struct KMeansResult {
  bool ok = false;              // false for k < 1, k > points, or a non-finite point
  std::vector<Vec2> centres;    // k centres
  std::vector<int> assignment;  // per point, index into centres
  std::vector<int> sizes;       // points per centre
  double inertia = 0.0;         // sum of squared distances to the assigned centre, m^2
  int iterations = 0;
  bool converged = false;
};

KMeansResult KMeans(const std::vector<Vec2>& points, int k, const KMeansOptions& options = {});

}  // namespace rtls::core
