// Per-anchor calibration from tags at known positions, on simulated ranges with known biases.
#include "core/batch/anchor_calibration.h"

#include <gtest/gtest.h>

#include <cmath>
#include <random>
#include <vector>

namespace rtls::core {
namespace {

std::vector<Vec3> Anchors() {
  return {{0, 0, 3}, {20, 0, 3.2}, {20, 14, 2.8}, {0, 14, 3}, {10, 0, 4}, {10, 14, 4.5}};
}

const double kBias[] = {0.10, 0.25, -0.05, 0.18, 0.30, 0.02};
const double kScale[] = {0.0, 0.002, -0.001, 0.0, 0.003, 0.001};

// Tags on a 1 m grid at 1.2 m height, `per_point` epochs each, ranges d = (1 + s) |p - a| + b + n.
std::vector<CalibrationEpoch> Simulate(double sigma, bool with_scale, int per_point,
                                       std::uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::normal_distribution<double> noise(0.0, sigma);
  const auto anchors = Anchors();
  std::vector<CalibrationEpoch> epochs;
  for (int x = 1; x < 20; x += 2) {
    for (int y = 1; y < 14; y += 2) {
      for (int k = 0; k < per_point; ++k) {
        CalibrationEpoch e;
        e.tag = Vec3(x, y, 1.2);
        for (int j = 0; j < 6; ++j) {
          const double s = with_scale ? kScale[j] : 0.0;
          e.ranges.push_back({j, (1.0 + s) * (e.tag - anchors[j]).norm() + kBias[j] + noise(rng)});
        }
        epochs.push_back(e);
      }
    }
  }
  return epochs;
}

TEST(AnchorCalibration, RecoversEachAnchorsBiasWithinItsSigma) {
  // 70 grid points x 5 epochs = 350 ranges per anchor, sigma 5 cm: a bias' standard error is about
  // 0.05 / sqrt(350) = 2.7 mm; its estimate must land within 4 of them and its reported sigma near
  // it.
  const auto epochs = Simulate(0.05, false, 5, 1);
  CalibrationOptions options;
  options.range_sigma = 0.05;
  options.loss = RobustLoss::kNone;
  const AnchorCalibration cal = CalibrateAnchorBiases(epochs, Anchors(), options);
  ASSERT_TRUE(cal.ok()) << SolveStatusName(cal.status);
  for (int j = 0; j < 6; ++j) {
    EXPECT_NEAR(cal.bias[j], kBias[j], 4.0 * 0.0027) << "anchor " << j;
    EXPECT_NEAR(cal.bias_sigma[j], 0.05 / std::sqrt(350.0), 0.0005) << "anchor " << j;
    EXPECT_EQ(cal.ranges_per_anchor[j], 350);
    EXPECT_EQ(cal.scale[j], 0.0);
  }
  EXPECT_EQ(cal.ranges_used, 2100);
  // Before: the biases' RMS (~0.18 m) plus noise; after: the noise alone, 0.05 m.
  EXPECT_GT(cal.rms_before, 0.15);
  EXPECT_NEAR(cal.rms_after, 0.05, 0.005);
}

TEST(AnchorCalibration, CorrectRemovesBiasAndScale) {
  AnchorCalibration cal;
  cal.bias = {0.2};
  cal.scale = {0.01};
  // (10.3 - 0.2) / 1.01 = 10.0
  EXPECT_NEAR(cal.Correct(0, 10.3), 10.0, 1e-12);
}

TEST(AnchorCalibration, EstimatesARangeProportionalScaleWhenAsked) {
  // Scales of up to 3e-3 (3 mm per metre) over ranges of 2-20 m: with them the residual falls to
  // the noise; the scales come back within 4 of their standard errors (reported by the covariance).
  const auto epochs = Simulate(0.03, true, 5, 2);
  CalibrationOptions options;
  options.range_sigma = 0.03;
  options.estimate_scale = true;
  const AnchorCalibration cal = CalibrateAnchorBiases(epochs, Anchors(), options);
  ASSERT_TRUE(cal.ok());
  for (int j = 0; j < 6; ++j) {
    ASSERT_GT(cal.scale_sigma[j], 0.0);
    EXPECT_NEAR(cal.scale[j], kScale[j], 4.0 * cal.scale_sigma[j]) << "anchor " << j;
    EXPECT_NEAR(cal.bias[j], kBias[j], 4.0 * cal.bias_sigma[j]) << "anchor " << j;
  }
  EXPECT_NEAR(cal.rms_after, 0.03, 0.003);
}

TEST(AnchorCalibration, RefinesAMisSurveyedAnchorUnderItsPrior) {
  // Anchor 2 surveyed 0.3 m off in x: with positions estimated (prior 0.5 m) the fit pulls it back
  // to within a few cm and the bias is still recovered.
  const auto epochs = Simulate(0.03, false, 3, 3);
  auto surveyed = Anchors();
  surveyed[2].x() += 0.3;
  CalibrationOptions options;
  options.range_sigma = 0.03;
  options.estimate_positions = true;
  options.position_prior_sigma = 0.5;
  const AnchorCalibration cal = CalibrateAnchorBiases(epochs, surveyed, options);
  ASSERT_TRUE(cal.ok());
  EXPECT_LT((cal.anchors[2] - Anchors()[2]).head<2>().norm(), 0.03);
  EXPECT_NEAR(cal.bias[2], kBias[2], 0.03);
  EXPECT_NEAR(cal.rms_after, 0.03, 0.004);

  CalibrationOptions fixed = options;
  fixed.estimate_positions = false;
  const AnchorCalibration stuck = CalibrateAnchorBiases(epochs, surveyed, fixed);
  // With the anchor held at the wrong place its ranges (1/6 of all) keep a position-dependent error
  // of up to 0.3 m: the overall residual RMS grows by a third or more.
  EXPECT_GT(stuck.rms_after, cal.rms_after * 1.3);
}

TEST(AnchorCalibration, HuberLossShrugsOffNlosRanges) {
  // 5 % of anchor 0's ranges come 1 m long (NLOS): least squares shifts its bias by 0.05 x 1 m = 5
  // cm; Huber at 2 sigma by (outliers / inliers) x 2 sigma = 0.053 x 0.1 m = 5 mm. Both compared
  // with the fit of the same ranges without the outliers, so the noise's own mean drops out.
  auto epochs = Simulate(0.05, false, 5, 4);
  const AnchorCalibration clean = CalibrateAnchorBiases(epochs, Anchors(), CalibrationOptions{});
  for (std::size_t k = 0; k < epochs.size(); k += 20) epochs[k].ranges[0].d += 1.0;
  CalibrationOptions huber;
  huber.range_sigma = 0.05;
  CalibrationOptions plain = huber;
  plain.loss = RobustLoss::kNone;
  const AnchorCalibration robust = CalibrateAnchorBiases(epochs, Anchors(), huber);
  const AnchorCalibration ls = CalibrateAnchorBiases(epochs, Anchors(), plain);
  ASSERT_TRUE(robust.ok());
  ASSERT_TRUE(ls.ok());
  EXPECT_GT(ls.bias[0] - clean.bias[0], 0.04);
  EXPECT_LT(std::abs(robust.bias[0] - clean.bias[0]), 0.008);
}

TEST(AnchorCalibration, AnchorsWithoutRangesKeepZeroAndBadInputIsRefused) {
  auto epochs = Simulate(0.05, false, 1, 5);
  for (auto& e : epochs) e.ranges.pop_back();     // anchor 5 never heard
  epochs[0].ranges.push_back({17, 3.0});          // unknown anchor index: skipped
  epochs[1].ranges.push_back({1, std::nan("")});  // skipped
  CalibrationOptions options;
  const AnchorCalibration cal = CalibrateAnchorBiases(epochs, Anchors(), options);
  ASSERT_TRUE(cal.ok());
  EXPECT_EQ(cal.ranges_per_anchor[5], 0);
  EXPECT_EQ(cal.bias[5], 0.0);
  EXPECT_EQ(cal.bias_sigma[5], 0.0);
  EXPECT_EQ(cal.ranges_used, 70 * 5);

  options.range_sigma = 0.0;
  EXPECT_EQ(CalibrateAnchorBiases(epochs, Anchors(), options).status, SolveStatus::kInvalidInput);
  EXPECT_EQ(CalibrateAnchorBiases({}, Anchors(), CalibrationOptions{}).status,
            SolveStatus::kTooFewAnchors);
}

}  // namespace
}  // namespace rtls::core
