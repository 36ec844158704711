#pragma once
// Command-line values of the tools, parsed strictly: the whole text must be a finite number within
// the option's range, and an error names the option and what it got ("--rate: expected a number,
// got \"x\""). std::atof would read "x" as 0 and "5x" as 5 without a word.

#include <cmath>
#include <cstdlib>
#include <optional>
#include <sstream>
#include <string>

namespace rtls::tools {

inline std::optional<double> ParseNumberArg(const std::string& name, const std::string& text,
                                            double lo, double hi, std::string* error) {
  char* end = nullptr;
  const double v = std::strtod(text.c_str(), &end);
  if (text.empty() || end == nullptr || *end != '\0' || !std::isfinite(v)) {
    *error = name + ": expected a number, got \"" + text + "\"";
    return std::nullopt;
  }
  if (v < lo || v > hi) {
    std::ostringstream ss;
    ss << name << ": " << text << " is out of range [" << lo << ", " << hi << "]";
    *error = ss.str();
    return std::nullopt;
  }
  return v;
}

// A whole number in [lo, hi] (|values| up to 2^53, exactly representable as a double).
inline std::optional<long long> ParseIntArg(const std::string& name, const std::string& text,
                                            long long lo, long long hi, std::string* error) {
  const std::optional<double> v =
      ParseNumberArg(name, text, static_cast<double>(lo), static_cast<double>(hi), error);
  if (!v) return std::nullopt;
  if (*v != std::floor(*v)) {
    *error = name + ": expected a whole number, got \"" + text + "\"";
    return std::nullopt;
  }
  return static_cast<long long>(*v);
}

}  // namespace rtls::tools
