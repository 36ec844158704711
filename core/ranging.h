// Two-way ranging: a distance from the raw intervals of one exchange (core::TwrExchange).
//   ra = initiator round trip, db = responder reply delay, rb = responder round trip,
//   da = initiator reply delay (the seeds' T1..T4).
//   single-sided (ss):   ToF = (ra - db) / 2
//   symmetric (sds):     ToF = ((ra - db) + (rb - da)) / 4                 (first paper, eq. 5-7)
//   asymmetric (ads):    ToF = (ra * rb - da * db) / (ra + rb + da + db)
//   distance = c * ToF - bias (the anchor's antenna-delay bias, metres).
// Clock drift, with the initiator's clock running at (1 + eA) and the responder's at (1 + eB):
//   ss  error = ToF * eA + Db * (eA - eB) / 2         (first paper's eq. 4, its sign: true -
//   measured) sds error = ToF * (eA + eB) / 2 + (Db - Da) * (eA - eB) / 4              (eq. 8) ads
//   error = ToF * (2 (1 + eA)(1 + eB) / (2 + eA + eB) - 1) ~ ToF * (eA + eB) / 2
// where Da, Db are the true reply delays. TwrDriftError below states them exactly.
#pragma once

#include <string>

#include "core/measurement.h"
#include "core/types.h"

namespace rtls::core {

enum class TwrFormula { kSingleSided, kSymmetric, kAsymmetric };  // "ss", "sds", "ads"

// One DW1000 time-stamp tick: 1 / (128 * 499.2 MHz) = 15.65 ps.
inline constexpr double kDwTickSeconds = 1.0 / (128.0 * 499.2e6);

// Reduces `value` (an interval in ticks of a `bits`-bit counter, 1 <= bits <= 62) into
// [0, 2^bits): what a difference of two wrapping counter readings means.
double UnwrapTicks(double value, int bits);

struct TwrOptions {
  // Counter width of tick intervals. 0 (auto): an interval in [0, 2^32) is kept; one in [-2^32, 0)
  // wrapped a 32-bit counter (the DW1000's 40-bit stamps truncated to 32 bits, as most firmware
  // sends them) and gets + 2^32; any other value is reduced modulo 2^40 (the full counter).
  // 32 or 40: always reduce modulo 2^bits. Seconds are never unwrapped.
  int counter_bits = 0;
  // An interval longer than this (s, after unwrapping) is refused as implausible: DW1000 reply
  // delays are 0.1-10 ms, and a 32-bit tick counter wraps every 67 ms.
  double max_interval = 0.1;
  // Largest relative clock offset between the two devices (100 ppm: 5x the 802.15.4 crystal spec).
  // A double-sided exchange may show a reply delay longer than its round trip by up to this share
  // of the delay (short range, long reply, drifting clocks); the formulas still hold there.
  double max_clock_offset = 1e-4;
};

struct TwrRange {
  Status status;  // ok, or the offending field ("twr.db: reply delay exceeds round trip ra")
  double distance = 0.0;  // m, c * tof - bias; may be slightly negative at very short range
  double tof = 0.0;       // s, time of flight before the bias correction, >= 0 when ok
  TwrFormula formula = TwrFormula::kSingleSided;  // the formula actually used
  bool ok() const { return status.ok(); }
};

// Distance of one exchange with `formula`. A double-sided formula on an exchange without rb and da
// falls back to single-sided (the contract: "without rb/da it is single-sided") and says so in
// TwrRange::formula; an exchange with only one of rb, da is refused, naming the missing one.
// Refused too: a non-finite interval, one negative after unwrapping or longer than max_interval,
// a reply delay longer than its round trip (single-sided: db > ra; double-sided: by more than
// max_clock_offset of the delay), a negative time of flight.
TwrRange ComputeTwrRange(const TwrExchange& exchange, TwrFormula formula, double bias = 0.0,
                         const TwrOptions& options = {});

// The exact ToF error (s, measured - true) of `formula` for a true time of flight `tof`, true reply
// delays `db` (responder) and `da` (initiator; unused by ss) and clock offsets eA (initiator), eB
// (responder), e.g. 20e-6 for +20 ppm. What a TWR with drifting clocks gets wrong, in closed form.
double TwrDriftError(TwrFormula formula, double tof, double db, double da, double e_initiator,
                     double e_responder);

// "ss", "sds", "ads"; and back (false for an unknown name).
const char* TwrFormulaName(TwrFormula formula);
bool ParseTwrFormula(const std::string& name, TwrFormula* formula);

}  // namespace rtls::core
