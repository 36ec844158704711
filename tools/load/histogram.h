// A latency histogram with 1 % relative resolution from 1 us to 100 s (log buckets), lock free:
// one thread records, any thread reads (relaxed atomics; a reader may miss the last few samples).
// Percentiles answer a bucket's upper edge, so they overstate by at most 1 %; the maximum is exact.
#pragma once

#include <array>
#include <atomic>
#include <cmath>
#include <cstdint>

namespace rtls::load {

class LatencyHistogram {
 public:
  static constexpr double kGrowth = 1.01;
  static constexpr int kBuckets = 1860;  // 1.01^1860 us > 100 s

  void Record(double seconds) {
    const double us = seconds * 1e6;
    int b = 0;
    if (us > 1.0) b = static_cast<int>(std::log(us) / std::log(kGrowth)) + 1;
    if (b >= kBuckets) b = kBuckets - 1;
    counts_[static_cast<std::size_t>(b)].fetch_add(1, std::memory_order_relaxed);
    total_.fetch_add(1, std::memory_order_relaxed);
    double prev = max_.load(std::memory_order_relaxed);
    while (seconds > prev &&
           !max_.compare_exchange_weak(prev, seconds, std::memory_order_relaxed)) {
    }
  }

  // A copy of the counts (for per-interval figures: the difference of two snapshots).
  struct Snapshot {
    std::array<std::uint64_t, kBuckets> counts{};
    std::uint64_t total = 0;
    double max = 0.0;  // the maximum since the start (not per interval)

    // The q-quantile (0..1) in seconds of the samples in `*this` minus `before`; 0 when none.
    double Quantile(double q, const Snapshot* before = nullptr) const {
      const std::uint64_t n = total - (before ? before->total : 0);
      if (n == 0) return 0.0;
      const double want = q * static_cast<double>(n);
      std::uint64_t seen = 0;
      for (int b = 0; b < kBuckets; ++b) {
        const auto i = static_cast<std::size_t>(b);
        seen += counts[i] - (before ? before->counts[i] : 0);
        if (static_cast<double>(seen) >= want) return std::pow(kGrowth, b) * 1e-6;
      }
      return std::pow(kGrowth, kBuckets) * 1e-6;
    }
    // The largest sample of the interval, to the bucket's upper edge (exact max when before =
    // null).
    double IntervalMax(const Snapshot* before) const {
      if (before == nullptr) return max;
      for (int b = kBuckets - 1; b >= 0; --b) {
        const auto i = static_cast<std::size_t>(b);
        if (counts[i] != before->counts[i]) return std::pow(kGrowth, b) * 1e-6;
      }
      return 0.0;
    }
  };

  Snapshot Take() const {
    Snapshot s;
    for (std::size_t i = 0; i < counts_.size(); ++i)
      s.counts[i] = counts_[i].load(std::memory_order_relaxed);
    s.total = total_.load(std::memory_order_relaxed);
    s.max = max_.load(std::memory_order_relaxed);
    return s;
  }

 private:
  std::array<std::atomic<std::uint64_t>, kBuckets> counts_{};
  std::atomic<std::uint64_t> total_{0};
  std::atomic<double> max_{0.0};
};

}  // namespace rtls::load
