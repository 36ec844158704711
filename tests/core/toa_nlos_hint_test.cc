// What the DW1000's power gap rssi - fp_rssi tells about a range, on real links labelled by their
// authors (../shared/data/kolakowski-nlos-twr: static EVK1000 pairs in a furnished flat, LOS /
// NLOS (direct path attenuated) / NDP NLOS (no direct path); README there). Error = the device's
// Dist - the surveyed 2D distance, minus the LOS links' median (+0.22 m: the per-device bias a site
// calibrates away).
// - Detection (a threshold on the gap) against the labels: at the engine's 6 dB it flags 82 % of
//   no-direct-path links and 52 % of attenuated ones at 16 % false alarms on LOS links.
// - Weighting: the Gaussian negative log-likelihood per range of the bias-free errors under
//   sigma_LOS * factor(gap) for no hint, the binary 3x above 6 dB, rejection above 6 dB, and the
//   graded NlosSigmaFactor (core/toa_solver.h). Lower is better calibrated, i.e. weights nearer the
//   inverse variances an ML solve needs.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <functional>
#include <sstream>
#include <string>
#include <vector>

#include "core/toa_solver.h"
#include "test_util.h"

namespace rtls::core {
namespace {

enum Label { kLos = 0, kNlos = 1, kNdp = 2 };
const char* const kLabelName[] = {"LOS", "NLOS", "NDP NLOS"};

struct Link {
  Label label = kLos;
  double error = 0.0;  // m, Dist - true 2D distance
  double gap = 0.0;    // dB, rsl - fsl
};

std::vector<Link> Load(const std::string& path) {
  std::vector<Link> out;
  std::ifstream in(path);
  std::string line;
  if (!std::getline(in, line)) return out;
  const auto chomp = [](std::string* l) {
    if (!l->empty() && l->back() == '\r') l->pop_back();  // the file has CRLF line ends
  };
  chomp(&line);
  std::vector<std::string> header;
  {
    std::stringstream ss(line);
    std::string c;
    while (std::getline(ss, c, ',')) header.push_back(c);
  }
  const auto col = [&](const char* name) {
    for (size_t k = 0; k < header.size(); ++k) {
      if (header[k] == name) return static_cast<int>(k);
    }
    return -1;
  };
  const int i_label = col("label"), i_true = col("true_dist_2d"), i_dist = col("dist"),
            i_rsl = col("rsl_dbm"), i_fsl = col("fsl_dbm");
  if (i_label < 0 || i_true < 0 || i_dist < 0 || i_rsl < 0 || i_fsl < 0) return out;
  while (std::getline(in, line)) {
    chomp(&line);
    std::vector<std::string> cells;
    std::stringstream ss(line);
    std::string c;
    while (std::getline(ss, c, ',')) cells.push_back(c);
    if (cells.size() < header.size()) continue;
    Link l;
    const std::string& lab = cells[static_cast<size_t>(i_label)];
    l.label = lab == "LOS" ? kLos : lab == "NLOS" ? kNlos : kNdp;
    l.error = std::stod(cells[static_cast<size_t>(i_dist)]) -
              std::stod(cells[static_cast<size_t>(i_true)]);
    l.gap =
        std::stod(cells[static_cast<size_t>(i_rsl)]) - std::stod(cells[static_cast<size_t>(i_fsl)]);
    out.push_back(l);
  }
  return out;
}

double Median(std::vector<double> v) {
  std::sort(v.begin(), v.end());
  return v.empty() ? 0.0 : v[v.size() / 2];
}

class KolakowskiNlos : public ::testing::Test {
 protected:
  void SetUp() override {
    const std::string path =
        std::string(RTLS_SHARED_DIR) + "/data/kolakowski-nlos-twr/kolakowski2018_ranges.csv";
    if (!std::ifstream(path).good()) GTEST_SKIP() << "recording not found: " << path;
    links_ = Load(path);
    ASSERT_GT(links_.size(), 5000u) << "unexpected columns or rows in " << path;
    std::vector<double> los;
    for (const Link& l : links_) {
      if (l.label == kLos) los.push_back(l.error);
    }
    bias_ = Median(los);
    double ss = 0.0;
    for (double e : los) ss += (e - bias_) * (e - bias_);
    sigma_los_ = std::sqrt(ss / static_cast<double>(los.size()));
  }
  // Share of links of `label` whose gap exceeds `threshold`.
  double Flagged(Label label, double threshold) const {
    int n = 0, k = 0;
    for (const Link& l : links_) {
      if (l.label != label) continue;
      ++n;
      k += l.gap > threshold ? 1 : 0;
    }
    return n > 0 ? static_cast<double>(k) / n : 0.0;
  }
  // Mean Gaussian NLL (nats per range, constant dropped) and RMS normalised error per label.
  double Nll(const std::function<double(double)>& factor, double rms_z[3]) const {
    double nll = 0.0;
    double z2[3] = {};
    int count[3] = {};
    for (const Link& l : links_) {
      const double s = sigma_los_ * factor(l.gap);
      const double z = (l.error - bias_) / s;
      nll += 0.5 * z * z + std::log(s);
      z2[l.label] += z * z;
      ++count[l.label];
    }
    for (int k = 0; k < 3; ++k) rms_z[k] = std::sqrt(z2[k] / std::max(count[k], 1));
    return nll / static_cast<double>(links_.size());
  }
  std::vector<Link> links_;
  double bias_ = 0.0;
  double sigma_los_ = 0.0;
};

TEST_F(KolakowskiNlos, ThePowerGapSeparatesNoDirectPathFromLineOfSight) {
  std::printf("%zu links; LOS bias %.3f m, LOS sigma %.3f m\n", links_.size(), bias_, sigma_los_);
  for (int k = 0; k < 3; ++k) {
    std::vector<double> e, g;
    for (const Link& l : links_) {
      if (l.label != k) continue;
      e.push_back(l.error - bias_);
      g.push_back(l.gap);
    }
    std::printf("%-8s %4zu links: error beyond the LOS bias median %+.3f m, gap median %.1f dB\n",
                kLabelName[k], e.size(), Median(e), Median(g));
  }
  std::printf("threshold dB | LOS flagged (false alarm) | NLOS detected | NDP detected\n");
  for (const double t : {3.0, 4.0, 5.0, 6.0, 7.0, 8.0, 10.0, 12.0}) {
    std::printf("%5.1f | %.3f | %.3f | %.3f\n", t, Flagged(kLos, t), Flagged(kNlos, t),
                Flagged(kNdp, t));
  }
  // Seen: at 6 dB LOS 0.156, NLOS 0.520, NDP 0.823; at 8 dB LOS 0.000, NDP 0.722.
  EXPECT_GE(Flagged(kNdp, 6.0), 0.75);
  EXPECT_LE(Flagged(kLos, 6.0), 0.20);
  EXPECT_GE(Flagged(kNdp, 8.0), 0.65);
  EXPECT_LE(Flagged(kLos, 8.0), 0.01);
  // Attenuated-direct-path links are told from LOS poorly: a threshold is no NLOS detector.
  EXPECT_LE(Flagged(kNlos, 6.0), 0.65);
}

TEST_F(KolakowskiNlos, TheGradedSigmaFitsTheErrorsBetterThanTheBinaryHint) {
  double z_none[3], z_binary[3], z_reject[3], z_graded[3];
  const double none = Nll([](double) { return 1.0; }, z_none);
  const double binary =
      Nll([](double g) { return g > 6.0 ? kNlosHintSigmaFactor : 1.0; }, z_binary);
  // Rejection as a sigma so large the range carries no weight (its NLL term is then log(s)).
  const double reject = Nll([](double g) { return g > 6.0 ? 1e3 : 1.0; }, z_reject);
  const double graded = Nll([](double g) { return NlosSigmaFactor(g); }, z_graded);
  const auto print = [](const char* name, double nll, const double* z) {
    std::printf("%-22s NLL %.3f nats/range; RMS error/sigma LOS %.2f NLOS %.2f NDP %.2f\n", name,
                nll, z[0], z[1], z[2]);
  };
  print("no hint", none, z_none);
  print("binary 3x above 6 dB", binary, z_binary);
  print("reject above 6 dB", reject, z_reject);
  print("graded (NlosSigmaFactor)", graded, z_graded);
  // Seen: none 6.57, binary 0.60, reject 2.93, graded 0.06 nats per range; NDP RMS z 6.5 / 2.8 /
  // 1.9 / 2.1. The graded factor leaves every class within about 2 sigmas of calibration.
  EXPECT_LT(graded, binary - 0.3);
  EXPECT_LT(binary, none);
  EXPECT_LT(graded, reject);
  for (int k = 0; k < 3; ++k) EXPECT_LT(z_graded[k], 2.5) << kLabelName[k];
  EXPECT_GT(z_binary[kNdp], 2.5);  // the binary hint leaves no-direct-path ranges overweighted
}

}  // namespace
}  // namespace rtls::core
