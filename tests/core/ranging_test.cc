#include "core/ranging.h"

#include <gtest/gtest.h>

#include <cmath>
#include <vector>

namespace rtls::core {
namespace {

// The intervals of one exchange as two drifting clocks measure them: the initiator's clock runs at
// (1 + ea), the responder's at (1 + eb); `db` and `da` are the true reply delays (s).
TwrExchange DriftingExchange(double tof, double db, double da, double ea, double eb) {
  TwrExchange x;
  x.unit = TimeUnit::kSeconds;
  x.ra = (2.0 * tof + db) * (1.0 + ea);
  x.db = db * (1.0 + eb);
  x.rb = (2.0 * tof + da) * (1.0 + eb);
  x.da = da * (1.0 + ea);
  return x;
}

const std::vector<double> kOffsets = {-20e-6, -5e-6, 0.0, 7e-6, 20e-6};
const std::vector<double> kReplyDelays = {0.2e-3, 0.5e-3, 1.0e-3, 2.0e-3};
// 30 m, 100 ns: longer than the worst drift below (2 ms * 40 ppm / 2 = 40 ns), so that even
// single-sided ToF stays positive.
constexpr double kTof = 30.0 / kSpeedOfLight;

TEST(SsTwr, DriftErrorIsHalfTheReplyDelayTimesTheClockOffsetDifference) {
  for (double ea : kOffsets) {
    for (double eb : kOffsets) {
      for (double db : kReplyDelays) {
        TwrExchange x = DriftingExchange(kTof, db, db, ea, eb);
        x.rb.reset();
        x.da.reset();
        const TwrRange r = ComputeTwrRange(x, TwrFormula::kSingleSided);
        ASSERT_TRUE(r.ok()) << r.status.message();
        const double error = r.tof - kTof;
        // (ra - db) / 2 - tof = tof * ea + db * (ea - eb) / 2 exactly (ranging.h); rounding of
        // ~2 ms intervals costs ~1e-19 s.
        EXPECT_NEAR(error, TwrDriftError(TwrFormula::kSingleSided, kTof, db, db, ea, eb), 1e-17);
        // The paper's eq. 4 drops tof * ea: at most 100 ns * 20 ppm = 2.0 ps (0.6 mm).
        EXPECT_NEAR(error, 0.5 * db * (ea - eb), 2.1e-12);
      }
    }
  }
  // Scale: 1 ms reply delay and 40 ppm between the clocks: 20 ns of ToF, 6 m of distance.
  const TwrExchange x = DriftingExchange(kTof, 1e-3, 1e-3, 20e-6, -20e-6);
  TwrExchange ss = x;
  ss.rb.reset();
  ss.da.reset();
  EXPECT_NEAR(ComputeTwrRange(ss, TwrFormula::kSingleSided).distance - 30.0,
              0.5 * 1e-3 * 40e-6 * kSpeedOfLight, 1e-3);  // + tof * ea = 0.6 mm
}

TEST(SdsTwr, DriftErrorShrinksWithEqualReplyDelays) {
  for (double ea : kOffsets) {
    for (double eb : kOffsets) {
      for (double db : kReplyDelays) {
        for (double da : kReplyDelays) {
          const TwrRange r =
              ComputeTwrRange(DriftingExchange(kTof, db, da, ea, eb), TwrFormula::kSymmetric);
          ASSERT_TRUE(r.ok()) << r.status.message();
          ASSERT_EQ(r.formula, TwrFormula::kSymmetric);
          const double error = r.tof - kTof;
          // tof (ea + eb) / 2 + (db - da)(ea - eb) / 4 exactly (eq. 8 with the ToF term kept).
          EXPECT_NEAR(error, TwrDriftError(TwrFormula::kSymmetric, kTof, db, da, ea, eb), 1e-17);
          // Eq. 8 drops tof (ea + eb) / 2: at most 100 ns * 20 ppm = 2.0 ps (0.6 mm).
          EXPECT_NEAR(error, 0.25 * (db - da) * (ea - eb), 2.1e-12);
          if (da == db) {
            // Equal reply delays leave only that term, against up to 20 ns of single-sided drift.
            EXPECT_LT(std::abs(error), 2.1e-12);
          }
        }
      }
    }
  }
}

TEST(AdsTwr, DriftErrorIsTheTofTimesTheMeanOffsetWhateverTheReplyDelays) {
  for (double ea : kOffsets) {
    for (double eb : kOffsets) {
      for (double db : kReplyDelays) {
        for (double da : kReplyDelays) {
          const TwrRange r =
              ComputeTwrRange(DriftingExchange(kTof, db, da, ea, eb), TwrFormula::kAsymmetric);
          ASSERT_TRUE(r.ok()) << r.status.message();
          const double error = r.tof - kTof;
          EXPECT_NEAR(error, TwrDriftError(TwrFormula::kAsymmetric, kTof, db, da, ea, eb), 1e-17);
          // ~ tof (ea + eb) / 2 <= 2.0 ps (0.6 mm): even 0.2 vs 2 ms reply delays cost nothing.
          EXPECT_LT(std::abs(error), 2.1e-12);
        }
      }
    }
  }
}

TEST(SdsTwr, UnequalReplyDelaysCostAQuarterOfTheirDifferenceTimesTheOffset) {
  // db 2 ms, da 0.2 ms, ea - eb = 40 ppm: (1.8 ms)(40e-6) / 4 = 18 ns, 5.4 m; ads stays exact.
  const TwrExchange x = DriftingExchange(kTof, 2e-3, 0.2e-3, 20e-6, -20e-6);
  EXPECT_NEAR(ComputeTwrRange(x, TwrFormula::kSymmetric).distance - 30.0,
              0.25 * 1.8e-3 * 40e-6 * kSpeedOfLight, 1e-6);
  EXPECT_NEAR(ComputeTwrRange(x, TwrFormula::kAsymmetric).distance, 30.0, 1e-6);
}

TEST(AdsTwr, ToleratesAReplyDelayLongerThanItsRoundTripByDrift) {
  // 1 m (3.3 ns), db 2 ms, eb - ea = 40 ppm: ra - db = 6.7 ns - 80 ns < 0, yet ads is exact; the
  // single-sided view of the same exchange has a negative ToF and is refused.
  const double tof = 1.0 / kSpeedOfLight;
  TwrExchange x = DriftingExchange(tof, 2e-3, 0.2e-3, -20e-6, 20e-6);
  ASSERT_LT(x.ra, x.db);
  const TwrRange r = ComputeTwrRange(x, TwrFormula::kAsymmetric);
  ASSERT_TRUE(r.ok()) << r.status.message();
  EXPECT_NEAR(r.distance, 1.0, 1e-6);
  EXPECT_FALSE(ComputeTwrRange(x, TwrFormula::kSingleSided).ok());
}

TEST(Ranging, TicksGiveTheSameDistanceAsSeconds) {
  const TwrExchange s = DriftingExchange(kTof, 1.128e-3, 0.9e-3, 3e-6, -2e-6);
  TwrExchange t = s;
  t.unit = TimeUnit::kDwTicks;
  t.ra = std::round(s.ra / kDwTickSeconds);
  t.db = std::round(s.db / kDwTickSeconds);
  t.rb = std::round(*s.rb / kDwTickSeconds);
  t.da = std::round(*s.da / kDwTickSeconds);
  for (TwrFormula f : {TwrFormula::kSingleSided, TwrFormula::kSymmetric, TwrFormula::kAsymmetric}) {
    // Rounding each interval to a tick (15.65 ps, 4.7 mm of path) moves the distance by < 1 cm.
    EXPECT_NEAR(ComputeTwrRange(t, f).distance, ComputeTwrRange(s, f).distance, 0.01);
  }
}

TEST(UnwrapTicks, ReducesIntoTheCountersRange) {
  EXPECT_EQ(UnwrapTicks(5.0, 32), 5.0);
  EXPECT_EQ(UnwrapTicks(-1.0, 32), 4294967295.0);
  EXPECT_EQ(UnwrapTicks(4294967296.0 + 7.0, 32), 7.0);
  EXPECT_EQ(UnwrapTicks(-1.0, 40), 1099511627775.0);
  EXPECT_EQ(UnwrapTicks(3.0 * 1099511627776.0 + 9.0, 40), 9.0);
}

TEST(Ranging, WrappedTickIntervalsAreUnwrapped) {
  TwrExchange x;
  x.unit = TimeUnit::kDwTicks;
  x.ra = 72110257.0;  // a Hanyang row: 10.21 m single-sided
  x.db = 72105904.0;
  const double expected = ComputeTwrRange(x, TwrFormula::kSingleSided).distance;
  // (4353 ticks / 2) * 15.65 ps * c = 10.21 m
  EXPECT_NEAR(expected, 4353.0 / 2.0 * kDwTickSeconds * kSpeedOfLight, 1e-9);

  TwrExchange w32 = x;  // the difference of two 32-bit readings across the wrap
  w32.ra = x.ra - 4294967296.0;
  EXPECT_DOUBLE_EQ(ComputeTwrRange(w32, TwrFormula::kSingleSided).distance, expected);

  TwrExchange w40 = x;  // the same across the 40-bit counter's wrap
  w40.db = x.db - 1099511627776.0;
  EXPECT_DOUBLE_EQ(ComputeTwrRange(w40, TwrFormula::kSingleSided).distance, expected);

  TwrExchange u64 = x;  // a 40-bit difference taken as an unsigned 64-bit number: 2^64 - 2^40 k
  u64.ra = x.ra + 3.0 * 1099511627776.0;
  EXPECT_DOUBLE_EQ(ComputeTwrRange(u64, TwrFormula::kSingleSided).distance, expected);

  TwrOptions o32;
  o32.counter_bits = 32;
  TwrExchange big = x;  // with 32-bit counters declared, 2 * 2^32 + ra is ra
  big.ra = x.ra + 2.0 * 4294967296.0;
  EXPECT_DOUBLE_EQ(ComputeTwrRange(big, TwrFormula::kSingleSided, 0.0, o32).distance, expected);
  // In auto mode the same value is a 134 ms interval of a 40-bit counter: longer than
  // max_interval (0.1 s), refused.
  EXPECT_FALSE(ComputeTwrRange(big, TwrFormula::kSingleSided).ok());
}

TEST(Ranging, BadInputsAreRefusedNamingTheField) {
  TwrExchange x = DriftingExchange(kTof, 1e-3, 1e-3, 0.0, 0.0);
  TwrExchange nan = x;
  nan.ra = std::nan("");
  TwrRange r = ComputeTwrRange(nan, TwrFormula::kAsymmetric);
  EXPECT_FALSE(r.ok());
  EXPECT_NE(r.status.message().find("twr.ra"), std::string::npos) << r.status.message();

  TwrExchange longer = x;  // reply delay longer than the round trip
  longer.db = x.ra + 1e-6;
  r = ComputeTwrRange(longer, TwrFormula::kSingleSided);
  EXPECT_NE(r.status.message().find("twr.db"), std::string::npos) << r.status.message();

  TwrExchange half = x;  // rb without da
  half.da.reset();
  r = ComputeTwrRange(half, TwrFormula::kSymmetric);
  EXPECT_NE(r.status.message().find("twr.da"), std::string::npos) << r.status.message();

  TwrExchange neg = x;  // seconds are not unwrapped: a negative interval is wrong
  neg.rb = -1e-3;
  r = ComputeTwrRange(neg, TwrFormula::kAsymmetric);
  EXPECT_NE(r.status.message().find("twr.rb"), std::string::npos) << r.status.message();

  TwrExchange da_long = x;
  da_long.da = *x.rb * 2.0;
  r = ComputeTwrRange(da_long, TwrFormula::kAsymmetric);
  EXPECT_NE(r.status.message().find("twr.da"), std::string::npos) << r.status.message();

  EXPECT_FALSE(ComputeTwrRange(x, TwrFormula::kSingleSided, std::nan("")).ok());
}

TEST(Ranging, DoubleSidedFormulaWithoutTheSecondExchangeFallsBackToSingleSided) {
  TwrExchange x = DriftingExchange(kTof, 1e-3, 1e-3, 0.0, 0.0);
  x.rb.reset();
  x.da.reset();
  const TwrRange r = ComputeTwrRange(x, TwrFormula::kAsymmetric);
  ASSERT_TRUE(r.ok());
  EXPECT_EQ(r.formula, TwrFormula::kSingleSided);
  EXPECT_NEAR(r.distance, 30.0, 1e-6);
}

TEST(Ranging, TheAnchorsBiasIsSubtracted) {
  const TwrExchange x = DriftingExchange(kTof, 1e-3, 1e-3, 0.0, 0.0);
  // 30 m true, 0.25 m antenna-delay bias: 29.75 m; tof stays the uncorrected one.
  const TwrRange r = ComputeTwrRange(x, TwrFormula::kAsymmetric, 0.25);
  EXPECT_NEAR(r.distance, 29.75, 1e-6);
  EXPECT_NEAR(r.tof, kTof, 1e-15);
}

TEST(TwrFormula, NamesRoundTrip) {
  for (TwrFormula f : {TwrFormula::kSingleSided, TwrFormula::kSymmetric, TwrFormula::kAsymmetric}) {
    TwrFormula back = TwrFormula::kSingleSided;
    ASSERT_TRUE(ParseTwrFormula(TwrFormulaName(f), &back));
    EXPECT_EQ(back, f);
  }
  TwrFormula unused;
  EXPECT_FALSE(ParseTwrFormula("tdoa", &unused));
}

}  // namespace
}  // namespace rtls::core
