#include "core/batch/static_batch.h"

#include <ceres/ceres.h>

#include <algorithm>
#include <cmath>
#include <vector>

#include "core/batch/range_cost.h"
#include "core/batch/toa_ceres.h"

namespace rtls::core {
namespace {

bool Usable(const RangeObservation& o) {
  return o.anchor.allFinite() && std::isfinite(o.range) && std::isfinite(o.sigma) && o.sigma > 0.0;
}

// Per-anchor pooled ranges: anchors are told apart by position (an epoch holds ranges, not ids).
struct AnchorPool {
  Vec3 anchor;
  double sigma;
  std::vector<double> ranges;
};

std::vector<AnchorPool> PoolByAnchor(const std::vector<std::vector<RangeObservation>>& epochs) {
  std::vector<AnchorPool> pools;
  for (const auto& epoch : epochs) {
    for (const auto& o : epoch) {
      if (!Usable(o)) continue;
      auto it = std::find_if(pools.begin(), pools.end(), [&](const AnchorPool& a) {
        return (a.anchor - o.anchor).norm() < 1e-6;
      });
      if (it == pools.end()) {
        pools.push_back(AnchorPool{o.anchor, o.sigma, {}});
        it = pools.end() - 1;
      }
      it->ranges.push_back(o.range);
    }
  }
  return pools;
}

double Median(std::vector<double> v) {
  const auto mid = v.begin() + static_cast<std::ptrdiff_t>(v.size() / 2);
  std::nth_element(v.begin(), mid, v.end());
  return *mid;
}

}  // namespace

StaticEstimate EstimateStaticPosition(const std::vector<std::vector<RangeObservation>>& epochs,
                                      std::optional<double> height, const StaticOptions& options,
                                      const Vec3* initial) {
  StaticEstimate est;
  const int dims = height ? 2 : 3;
  if ((height && !std::isfinite(*height)) || (initial != nullptr && !initial->allFinite())) {
    est.status = SolveStatus::kInvalidInput;
    return est;
  }
  std::vector<AnchorPool> pools = PoolByAnchor(epochs);
  if (static_cast<int>(pools.size()) < dims + 1) {
    est.status = SolveStatus::kTooFewAnchors;
    return est;
  }

  Vec3 start;
  if (initial != nullptr) {
    start = *initial;
  } else {
    // The medians of each anchor's ranges make one clean epoch, robust to a share of NLOS ranges.
    std::sort(pools.begin(), pools.end(), [](const AnchorPool& a, const AnchorPool& b) {
      return a.ranges.size() > b.ranges.size();
    });
    std::vector<RangeObservation> medians;
    for (const auto& pool : pools) {
      if (static_cast<int>(medians.size()) == kMaxAnchorsPerEpoch) break;
      medians.push_back(RangeObservation{pool.anchor, Median(pool.ranges), pool.sigma, false});
    }
    const std::optional<Vec3> lin =
        LinearToaStart(medians.data(), static_cast<int>(medians.size()), height);
    if (!lin) {
      est.status = SolveStatus::kDegenerateGeometry;
      return est;
    }
    start = *lin;
  }
  if (height) start.z() = *height;

  double x[3] = {start.x(), start.y(), start.z()};
  ceres::Problem problem;
  for (const auto& epoch : epochs) {
    bool any = false;
    for (const auto& o : epoch) {
      if (!Usable(o)) continue;
      ceres::CostFunction* cost =
          height ? batch::RangeCost<2>::Create(o.anchor, o.range, o.sigma, *height)
                 : batch::RangeCost<3>::Create(o.anchor, o.range, o.sigma);
      problem.AddResidualBlock(cost, batch::MakeLoss(options.loss, options.loss_scale), x);
      ++est.ranges_used;
      any = true;
    }
    if (any) ++est.epochs;
  }
  // Two or three unknowns and thousands of residuals: the normal equations are tiny and well
  // scaled.
  const ceres::Solver::Options solver_options =
      batch::BatchSolverOptions(ceres::DENSE_NORMAL_CHOLESKY, options.max_iterations);
  ceres::Solver::Summary summary;
  ceres::Solve(solver_options, &problem, &summary);

  est.pos = Vec3(x[0], x[1], height ? *height : x[2]);
  est.iterations = std::max(0, static_cast<int>(summary.iterations.size()) - 1);
  Mat3 info = Mat3::Zero();
  std::vector<Vec3> bias_sens(pools.size(), Vec3::Zero());  // s_j of StaticOptions::bias_sigma
  double sq = 0.0, chi2 = 0.0;
  for (const auto& epoch : epochs) {
    for (const auto& o : epoch) {
      if (!Usable(o)) continue;
      const double r = o.range - (est.pos - o.anchor).norm();
      const double w = batch::LossWeight(options.loss, options.loss_scale, r / o.sigma);
      sq += r * r;
      chi2 += w * r * r / (o.sigma * o.sigma);
      info += w * RangeInformation(o, est.pos);
      if (options.bias_sigma > 0.0) {
        const Vec3 v = est.pos - o.anchor;
        const double norm = v.norm();
        if (norm > 1e-9) {
          for (std::size_t j = 0; j < pools.size(); ++j) {
            if ((pools[j].anchor - o.anchor).norm() < 1e-6) {
              bias_sens[j] += w * (v / norm) / (o.sigma * o.sigma);
              break;
            }
          }
        }
      }
    }
  }
  est.residual_rms = std::sqrt(sq / std::max(est.ranges_used, 1));
  const int dof = est.ranges_used - dims;
  est.chi2_per_dof = dof > 0 ? chi2 / dof : 0.0;
  if (!est.pos.allFinite() || summary.termination_type == ceres::FAILURE ||
      summary.termination_type == ceres::NO_CONVERGENCE) {
    est.status = SolveStatus::kNotConverged;
    return est;
  }
  const std::optional<Mat3> cov = InvertInformation(info, dims);
  if (!cov) {
    est.status = SolveStatus::kDegenerateGeometry;
    return est;
  }
  est.cov = *cov;
  if (options.scale_cov_by_residuals) est.cov *= std::max(1.0, est.chi2_per_dof);
  if (options.bias_sigma > 0.0) {
    Mat3 middle = Mat3::Zero();
    for (Vec3 sj : bias_sens) {
      if (height) sj.z() = 0.0;  // a 2D solve's z is given, not estimated
      middle += sj * sj.transpose();
    }
    est.cov += *cov * middle * *cov * (options.bias_sigma * options.bias_sigma);
  }
  est.status = SolveStatus::kOk;
  return est;
}

std::optional<Mat3> StaticCrb(const std::vector<std::vector<RangeObservation>>& epochs,
                              const Vec3& p, bool planar) {
  Mat3 info = Mat3::Zero();
  for (const auto& epoch : epochs) {
    for (const auto& o : epoch) {
      if (Usable(o)) info += RangeInformation(o, p);
    }
  }
  return InvertInformation(info, planar ? 2 : 3);
}

}  // namespace rtls::core
