#include "core/ranging.h"

#include <cmath>
#include <string>

namespace rtls::core {
namespace {

constexpr double kTwo32 = 4294967296.0;     // 2^32
constexpr double kTwo40 = 1099511627776.0;  // 2^40

// Brings one raw interval to seconds, or names why it cannot be used.
Status Interval(const char* field, double raw, const TwrExchange& x, const TwrOptions& options,
                double* seconds) {
  if (!std::isfinite(raw)) return Status::Error(std::string("twr.") + field + ": not finite");
  double value = raw;
  if (x.unit == TimeUnit::kDwTicks) {
    if (options.counter_bits > 0) {
      value = UnwrapTicks(value, options.counter_bits);
    } else if (value < 0.0 && value >= -kTwo32) {
      value += kTwo32;
    } else if (value < 0.0 || value >= kTwo40) {
      value = UnwrapTicks(value, 40);
    }
    value *= kDwTickSeconds;
  }
  if (value < 0.0) return Status::Error(std::string("twr.") + field + ": negative interval");
  if (value > options.max_interval) {
    return Status::Error(std::string("twr.") + field + ": interval longer than " +
                         std::to_string(options.max_interval) + " s");
  }
  *seconds = value;
  return Status::Ok();
}

}  // namespace

double UnwrapTicks(double value, int bits) {
  if (bits < 1) bits = 1;
  if (bits > 62) bits = 62;
  const double modulus = std::ldexp(1.0, bits);
  double r = std::fmod(value, modulus);  // exact for doubles; keeps the sign of value
  if (r < 0.0) r += modulus;
  return r;
}

TwrRange ComputeTwrRange(const TwrExchange& exchange, TwrFormula formula, double bias,
                         const TwrOptions& options) {
  TwrRange out;
  out.formula = formula;
  if (!std::isfinite(bias)) {
    out.status = Status::Error("anchor.bias: not finite");
    return out;
  }
  double ra = 0.0, db = 0.0;
  if (Status s = Interval("ra", exchange.ra, exchange, options, &ra); !s.ok()) {
    out.status = s;
    return out;
  }
  if (Status s = Interval("db", exchange.db, exchange, options, &db); !s.ok()) {
    out.status = s;
    return out;
  }
  const double slack = formula == TwrFormula::kSingleSided ? 0.0 : options.max_clock_offset;
  if (db > ra + slack * db) {
    out.status = Status::Error("twr.db: reply delay exceeds round trip ra");
    return out;
  }
  const bool has_rb = exchange.rb.has_value();
  const bool has_da = exchange.da.has_value();
  if (formula != TwrFormula::kSingleSided && has_rb != has_da) {
    out.status = Status::Error(has_rb ? "twr.da: missing while rb is given"
                                      : "twr.rb: missing while da is given");
    return out;
  }
  if (formula != TwrFormula::kSingleSided && !has_rb) {
    out.formula = TwrFormula::kSingleSided;
    if (db > ra) {
      out.status = Status::Error("twr.db: reply delay exceeds round trip ra");
      return out;
    }
  }

  double tof = 0.0;
  if (out.formula == TwrFormula::kSingleSided) {
    tof = 0.5 * (ra - db);
  } else {
    double rb = 0.0, da = 0.0;
    if (Status s = Interval("rb", *exchange.rb, exchange, options, &rb); !s.ok()) {
      out.status = s;
      return out;
    }
    if (Status s = Interval("da", *exchange.da, exchange, options, &da); !s.ok()) {
      out.status = s;
      return out;
    }
    if (da > rb + slack * da) {
      out.status = Status::Error("twr.da: reply delay exceeds round trip rb");
      return out;
    }
    const double x = ra - db;  // 2 ToF + drift as the initiator sees it
    const double y = rb - da;  // 2 ToF + drift as the responder sees it
    if (out.formula == TwrFormula::kSymmetric) {
      tof = 0.25 * (x + y);
    } else {
      // ra rb - da db = x da + y db + x y exactly (ra = db + x, rb = da + y): the same value
      // without cancelling two products of ~1e-3 s each.
      const double sum = ra + rb + da + db;
      tof = sum > 0.0 ? (x * da + y * db + x * y) / sum : 0.0;
    }
  }
  if (!(tof >= 0.0)) {
    out.status = Status::Error("twr: negative time of flight");
    return out;
  }
  out.tof = tof;
  out.distance = kSpeedOfLight * tof - bias;
  return out;
}

double TwrDriftError(TwrFormula formula, double tof, double db, double da, double e_initiator,
                     double e_responder) {
  const double ea = e_initiator, eb = e_responder;
  switch (formula) {
    case TwrFormula::kSingleSided:
      // ((2 tof + Db)(1 + eA) - Db (1 + eB)) / 2 - tof
      return tof * ea + 0.5 * db * (ea - eb);
    case TwrFormula::kSymmetric:
      // ra = (2 tof + Db)(1 + eA), db = Db (1 + eB), rb = (2 tof + Da)(1 + eB), da = Da (1 + eA)
      return 0.5 * tof * (ea + eb) + 0.25 * (db - da) * (ea - eb);
    case TwrFormula::kAsymmetric:
      // (1 + eA)(1 + eB) factors out of ra rb - da db and (2 + eA + eB) out of the sum.
      return tof * (2.0 * (1.0 + ea) * (1.0 + eb) / (2.0 + ea + eb) - 1.0);
  }
  return 0.0;
}

const char* TwrFormulaName(TwrFormula formula) {
  switch (formula) {
    case TwrFormula::kSingleSided:
      return "ss";
    case TwrFormula::kSymmetric:
      return "sds";
    case TwrFormula::kAsymmetric:
      return "ads";
  }
  return "ads";
}

bool ParseTwrFormula(const std::string& name, TwrFormula* formula) {
  if (name == "ss") {
    *formula = TwrFormula::kSingleSided;
  } else if (name == "sds") {
    *formula = TwrFormula::kSymmetric;
  } else if (name == "ads") {
    *formula = TwrFormula::kAsymmetric;
  } else {
    return false;
  }
  return true;
}

}  // namespace rtls::core
