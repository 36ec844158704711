// What the anchors report, in core types: one struct per contract report type (CONTRACT.md section
// 2). The server's codec validates the wire JSON and produces these; the simulator produces them
// too.
#pragma once

#include <cstdint>
#include <optional>
#include <string>
#include <variant>
#include <vector>

namespace rtls::core {

// One distance from a tag to an anchor, already computed by the hardware (metres).
struct Range {
  std::string anchor;
  double d = 0.0;
  std::optional<double> rssi;     // received power, dBm
  std::optional<double> fp_rssi;  // first-path power, dBm; rssi - fp_rssi > ~6 dB hints NLOS
};

// `ranges`: one epoch of distances from one tag.
struct RangeEpoch {
  std::string tag;
  double t = 0.0;  // measurement time, s since the UNIX epoch
  std::vector<Range> ranges;
};

enum class TimeUnit { kSeconds, kDwTicks };

// `twr`: the raw intervals of one (double-sided) two-way-ranging exchange, as the seeds' T1..T4.
// ra = initiator round trip, db = responder reply delay, rb = responder round trip, da = initiator
// reply delay. Without rb/da the exchange is single-sided.
struct TwrExchange {
  std::string tag;
  std::string anchor;
  double t = 0.0;
  TimeUnit unit = TimeUnit::kSeconds;
  double ra = 0.0;
  double db = 0.0;
  std::optional<double> rb;
  std::optional<double> da;
};

struct TdoaArrival {
  std::string anchor;
  double toa = 0.0;  // s, in the anchors' common clock
};

// A range difference dd = |p - b| - |p - a| (metres).
struct TdoaPair {
  std::string a;
  std::string b;
  double dd = 0.0;
};

// `tdoa`: one blink of a tag, as arrival times or as range differences (one of the two is filled).
struct TdoaBlink {
  std::string tag;
  double t = 0.0;
  std::optional<std::uint32_t> seq;
  std::vector<TdoaArrival> arrivals;
  std::vector<TdoaPair> pairs;
};

// A position computed elsewhere (an omlox provider's pushed Location, CONTRACT.md section 8): the
// engine takes it as a fix of `tag` (zone membership, zone events, proximity), with no solver.
struct PositionReport {
  std::string tag;
  double t = 0.0;
  double x = 0.0;  // site frame, metres
  double y = 0.0;
  double z = 0.0;
  std::optional<double> accuracy;  // m, horizontal 1-sigma; none: unknown
};

using Measurement = std::variant<RangeEpoch, TwrExchange, TdoaBlink, PositionReport>;

// The tag a measurement is of.
inline const std::string& TagOf(const Measurement& m) {
  return std::visit([](const auto& v) -> const std::string& { return v.tag; }, m);
}

// `anchor_ranges` (v1.1): distances one anchor measured to other anchors, for the anchors'
// self-survey (core/batch/anchor_survey.h). Not a Measurement: they never reach the Engine and
// never move an anchor by themselves; the server stores them.
struct AnchorRangeReport {
  std::string anchor;         // the anchor that measured
  double t = 0.0;             // measurement time, s since the UNIX epoch
  std::vector<Range> ranges;  // Range::anchor is the other anchor; rssi / fp_rssi unused
};

}  // namespace rtls::core
