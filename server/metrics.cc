#include "server/metrics.h"

#include "core/fix_json.h"

namespace rtls::server {

void DurationHistogram::Observe(double seconds) {
  std::size_t i = 0;
  while (i < kBounds.size() && seconds > kBounds[i]) ++i;
  buckets_[i].fetch_add(1, std::memory_order_relaxed);
  double sum = sum_.load(std::memory_order_relaxed);
  while (!sum_.compare_exchange_weak(sum, sum + seconds, std::memory_order_relaxed)) {
  }
}

void DurationHistogram::Append(const char* name, const char* help, std::string* out) const {
  const std::string base(name);
  *out += "# HELP " + base + ' ' + help + "\n# TYPE " + base + " histogram\n";
  std::int64_t cumulative = 0;
  for (std::size_t i = 0; i <= kBounds.size(); ++i) {
    cumulative += buckets_[i].load(std::memory_order_relaxed);
    *out += base + "_bucket{le=\"";
    if (i < kBounds.size()) {
      core::AppendJsonNumber(kBounds[i], out);
    } else {
      *out += "+Inf";
    }
    *out += "\"} " + std::to_string(cumulative) + '\n';
  }
  *out += base + "_sum ";
  core::AppendJsonNumber(sum_.load(std::memory_order_relaxed), out);
  // _count equals the +Inf bucket (read once above), so a scrape never sees them disagree.
  *out += '\n' + base + "_count " + std::to_string(cumulative) + '\n';
}

void AppendMetric(const char* name, const char* type, const char* help, double value,
                  std::string* out) {
  *out += "# HELP ";
  *out += name;
  *out += ' ';
  *out += help;
  *out += "\n# TYPE ";
  *out += name;
  *out += ' ';
  *out += type;
  *out += '\n';
  *out += name;
  *out += ' ';
  core::AppendJsonNumber(value, out);  // shortest round-trip text; Prometheus reads it as a float
  *out += '\n';
}

}  // namespace rtls::server
