// The two papers' experiments rebuilt in simulation, side by side with their published numbers
// (../shared/seeds/SUMMARY.md). Each experiment returns a table (Markdown and CSV) and the figures
// the acceptance test checks. The noise of each is set to match the paper's raw figures; every
// choice is stated in the table's note. Deterministic for a given seed.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "core/site.h"

namespace rtls::eval {

struct Table {
  std::string id;  // file stem of the CSV: "paper1_table1_ranging"
  std::string title;
  std::vector<std::string> header;
  std::vector<std::vector<std::string>> rows;
  std::string note;  // how it was made: noise, rates, seeds

  std::string ToMarkdown() const;
  std::string ToCsv() const;
};

struct EvalOptions {
  std::uint64_t seed = 1;
  bool quick = false;  // fewer samples (the test's short version)
};

// Paper 1, table 1: ranging error at 10-50 m for TWR (single-sided), SDS-TWR and the asymmetric
// double-sided formula, from raw exchanges with drifting crystals.
struct RangingResult {
  Table table;
  std::vector<double> distance;                                             // m
  std::vector<double> sds_within_100mm, ads_within_100mm, ss_within_100mm;  // shares
};
RangingResult RunRanging(const EvalOptions& options);

// Paper 1, table 2: static positioning at its five points with TWR and SDS-TWR ranges: the paper's
// linear solver vs our Gauss-Newton per epoch and our batch estimator over the dwell.
struct StaticResult {
  Table table;
  std::vector<double> paper_sds_deviation, ours_batch_deviation;  // m, per point
};
StaticResult RunStatic(const core::Site& agri, const EvalOptions& options);

// Paper 1, table 3: walking the nine aisle paths: mean deviation from the path and its RMS, raw
// fixes vs our tracker (without and with the lane constraint).
struct DynamicResult {
  Table table;
  std::vector<double> paper_mean, raw_mean, tracker_mean, lane_mean;  // m, per path
};
DynamicResult RunDynamic(const core::Site& agri, const EvalOptions& options);

// Static items: our batch estimator's RMSE against its batch Cramer-Rao bound, over many dwells.
struct ItemsResult {
  Table table;
  double rmse = 0.0, crb = 0.0;  // m
};
ItemsResult RunItems(const core::Site& agri, const EvalOptions& options);

// Paper 2, table 1: static TDOA points: K-means over the fixes vs our robust batch estimator.
struct GreenhouseStaticResult {
  Table table;
  double kmeans_mean_error = 0.0, batch_mean_error = 0.0;  // m
};
GreenhouseStaticResult RunGreenhouseStatic(const core::Site& greenhouse,
                                           const EvalOptions& options);

// Paper 2, tables 2-4: the robot along the rows at 0.1, 0.2, 0.3 m/s: share of fixes within 0-8 cm,
// 8-15 cm, > 15 cm for raw TDOA, the paper's heading-line projection and our tracker.
struct GreenhouseDynamicResult {
  Table table;
  std::vector<double> speed;                                             // m/s
  std::vector<double> raw_within8, projection_within8, tracker_within8;  // shares
};
GreenhouseDynamicResult RunGreenhouseDynamic(const core::Site& greenhouse,
                                             const EvalOptions& options);

}  // namespace rtls::eval
