// The 3D tracker's consistency: Monte Carlo runs of the constant-velocity (CWNA) model it assumes,
// fed with 3D fixes (the height less certain than x, y, as a ceiling site's) or with one range at
// a time to anchors on two levels. The normalised estimation error squared (NEES) of its state,
// averaged over runs, must lie within its chi-square bounds; the ranges' NIS averages to 1.
// Seeded; gates opened wide so that no update is refused (the test is of the filter's algebra).
#include <gtest/gtest.h>

#include <Eigen/Cholesky>
#include <cmath>
#include <cstdio>
#include <random>
#include <vector>

#include "core/tracker.h"

namespace rtls::core {
namespace {

constexpr int kRuns = 200;
constexpr int kSteps = 150;
constexpr double kDt = 0.1;
constexpr double kAccel = 0.5;  // m/s^2, the CWNA sigma of truth and filter alike

TrackerOptions WideOpen() {
  TrackerOptions o;
  o.accel_sigma = kAccel;
  o.fix_gate = o.fix_gate_3d = o.range_gate = 1e12;
  o.max_speed = 1e6;
  o.max_gap = 1e6;
  o.max_position_sigma = 1e6;
  o.init_velocity_sigma = 1.0;
  return o;
}

// Chi-square quantile by Wilson-Hilferty (good to a fraction of a percent at hundreds of dof).
double ChiSquareQuantile(double dof, double z) {
  const double a = 2.0 / (9.0 * dof);
  const double c = 1.0 - a + z * std::sqrt(a);
  return dof * c * c * c;
}

// Truth: CWNA, exactly the filter's model, drawn with its Q.
struct Truth {
  Eigen::Matrix<double, 6, 1> x;
};

void Step(Eigen::Matrix<double, 6, 1>* x, std::mt19937_64* rng) {
  const Tracker3D::Covariance q = Tracker3D::ProcessNoise(kDt, kAccel);
  const Eigen::LLT<Tracker3D::Covariance> llt(q);
  std::normal_distribution<double> n01;
  Eigen::Matrix<double, 6, 1> w;
  for (int i = 0; i < 6; ++i) w(i) = n01(*rng);
  *x = Tracker3D::Transition(kDt) * *x + llt.matrixL() * w;
}

double Nees(const Tracker3D& tr, const Eigen::Matrix<double, 6, 1>& x) {
  const Eigen::Matrix<double, 6, 1> e = tr.state() - x;
  return e.dot(tr.covariance().ldlt().solve(e));
}

// Per step: the mean NEES over runs; `inside` the share of steps whose mean lies within the
// two-sided 95 % bounds of chi-square(6 runs) / runs.
struct NeesResult {
  double mean = 0.0;
  double inside = 0.0;
  double lo = 0.0, hi = 0.0;
  double range_nis = 0.0;
};

NeesResult RunMonteCarlo(bool ranges, std::uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::normal_distribution<double> n01;
  // A fix's covariance: 5 cm in x, y, 25 cm in height, correlated a little.
  Mat3 r;
  r << 0.0025, 0.0005, 0.0, 0.0005, 0.0025, 0.001, 0.0, 0.001, 0.0625;
  const Eigen::LLT<Mat3> r_llt(r);
  const std::vector<Vec3> anchors = {{0, 0, 0.3},  {8, 0, 2.5}, {8, 6, 0.3}, {0, 6, 2.5},
                                     {4, -1, 2.6}, {9, 3, 0.2}, {4, 7, 2.4}, {-1, 3, 0.4}};
  const double range_sigma = 0.08;
  std::vector<double> sum(kSteps, 0.0);
  double nis_sum = 0.0;
  int nis_n = 0;
  for (int run = 0; run < kRuns; ++run) {
    Eigen::Matrix<double, 6, 1> x;
    x << 4.0, 3.0, 1.2, 0.0, 0.0, 0.0;
    // The first fix starts the track; its velocity prior must cover the truth's (1 m/s sigma).
    for (int i = 3; i < 6; ++i) x(i) = n01(rng);
    Tracker3D tr(WideOpen());
    double t = 100.0;
    Vec3 noise(n01(rng), n01(rng), n01(rng));
    EXPECT_EQ(tr.UpdateFix(t, x.head<3>() + r_llt.matrixL() * noise, r), TrackUpdate::kInitialized);
    for (int k = 0; k < kSteps; ++k) {
      t += kDt;
      Step(&x, &rng);
      if (ranges) {
        const Vec3& a = anchors[static_cast<size_t>(k) % anchors.size()];
        const double d = (x.head<3>() - a).norm() + range_sigma * n01(rng);
        EXPECT_EQ(tr.UpdateRange(t, a, d, range_sigma), TrackUpdate::kAccepted);
        if (k >= 20) {
          nis_sum += tr.last_nis();
          ++nis_n;
        }
      } else {
        noise = Vec3(n01(rng), n01(rng), n01(rng));
        EXPECT_EQ(tr.UpdateFix(t, x.head<3>() + r_llt.matrixL() * noise, r),
                  TrackUpdate::kAccepted);
      }
      sum[static_cast<size_t>(k)] += Nees(tr, x);
    }
  }
  NeesResult res;
  res.lo = ChiSquareQuantile(6.0 * kRuns, -1.959964) / kRuns;
  res.hi = ChiSquareQuantile(6.0 * kRuns, 1.959964) / kRuns;
  int inside = 0, counted = 0;
  double total = 0.0;
  for (int k = 20; k < kSteps; ++k) {  // after the start's transient (one range a step)
    const double m = sum[static_cast<size_t>(k)] / kRuns;
    total += m;
    ++counted;
    if (m >= res.lo && m <= res.hi) ++inside;
  }
  res.mean = total / counted;
  res.inside = static_cast<double>(inside) / counted;
  res.range_nis = nis_n > 0 ? nis_sum / nis_n : 0.0;
  return res;
}

TEST(Tracker3D, NeesOfFixUpdatesLiesWithinItsChiSquareBounds) {
  const NeesResult r = RunMonteCarlo(/*ranges=*/false, 21);
  std::printf("3D fixes: mean NEES %.3f (6 expected), %.1f %% of steps within [%.3f, %.3f]\n",
              r.mean, 100.0 * r.inside, r.lo, r.hi);
  // The mean over 130 steps x 200 runs has a sd of about 6 * sqrt(2 / 6 / 26000) = 0.02 (steps
  // correlated: a few times more); each step's mean lies within its 95 % bounds 95 % of the time.
  EXPECT_NEAR(r.mean, 6.0, 0.25);
  EXPECT_GE(r.inside, 0.85);
}

TEST(Tracker3D, NeesOfOneRangeAtATimeLiesWithinItsChiSquareBounds) {
  const NeesResult r = RunMonteCarlo(/*ranges=*/true, 22);
  std::printf(
      "3D one range a step: mean NEES %.3f (6 expected), %.1f %% of steps within "
      "[%.3f, %.3f], range NIS %.3f (1 expected)\n",
      r.mean, 100.0 * r.inside, r.lo, r.hi, r.range_nis);
  // The EKF linearises |p - a| at 8 cm noise and 2-8 m distances: a second-order term of
  // sigma^2 / d, below a millimetre, so it stays consistent.
  EXPECT_NEAR(r.mean, 6.0, 0.4);
  EXPECT_GE(r.inside, 0.8);
  EXPECT_NEAR(r.range_nis, 1.0, 0.1);
}

// The range update's Jacobian against a numeric one, in 3D (z enters the range).
TEST(Tracker3D, RangeJacobianMatchesANumericOne) {
  Tracker3D::State x;
  x << 1.0, 2.0, 0.7, 0.3, -0.2, 0.1;
  const Vec3 a(4.0, -1.0, 2.5);
  double d = 0.0;
  Eigen::Matrix<double, 1, 6> j;
  ASSERT_TRUE(Tracker3D::RangeModel(x, a, 0.0, &d, &j));
  for (int i = 0; i < 6; ++i) {
    Tracker3D::State xp = x, xm = x;
    xp(i) += 1e-6;
    xm(i) -= 1e-6;
    double dp = 0.0, dm = 0.0;
    Eigen::Matrix<double, 1, 6> unused;
    ASSERT_TRUE(Tracker3D::RangeModel(xp, a, 0.0, &dp, &unused));
    ASSERT_TRUE(Tracker3D::RangeModel(xm, a, 0.0, &dm, &unused));
    EXPECT_NEAR(j(i), (dp - dm) / 2e-6, 1e-8) << i;
  }
  EXPECT_NE(j(2), 0.0);  // the height is measured
}

}  // namespace
}  // namespace rtls::core
