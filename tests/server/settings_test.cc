// Server settings: the documented file parses to its defaults, keys override, typos are refused.
#include "server/settings.h"

#include <gtest/gtest.h>

#include "test_util.h"

namespace rtls::server {
namespace {

TEST(Settings, TheDocumentedFileParsesAndMatchesTheDefaults) {
  Settings s;
  const core::Status status = LoadSettingsFile(testing::SourceFile("config/server.json"), &s);
  ASSERT_TRUE(status.ok()) << status.message();
  const Settings defaults;
  EXPECT_EQ(s.flush_interval_ms, defaults.flush_interval_ms);
  EXPECT_EQ(s.batch_rows, defaults.batch_rows);
  EXPECT_EQ(s.engine_queue_capacity, defaults.engine_queue_capacity);
  EXPECT_EQ(s.engine.twr_formula, defaults.engine.twr_formula);
  EXPECT_DOUBLE_EQ(s.engine.twr_window, defaults.engine.twr_window);
  EXPECT_EQ(s.engine.solver.rejection, defaults.engine.solver.rejection);
  EXPECT_EQ(s.engine.solver.max_iterations, defaults.engine.solver.max_iterations);
  EXPECT_EQ(s.http.threads, defaults.http.threads);
  EXPECT_EQ(s.limits.max_body_bytes, defaults.limits.max_body_bytes);
  EXPECT_EQ(s.ws.batch_ms, defaults.ws.batch_ms);
  EXPECT_EQ(s.chunk_fixes, defaults.chunk_fixes);
  EXPECT_EQ(s.checkpoint_pages, defaults.checkpoint_pages);
  EXPECT_TRUE(s.cors_origins.empty());
  EXPECT_EQ(s.engine.range_offset, defaults.engine.range_offset);
  // The front door's (issue #19).
  EXPECT_EQ(s.http.max_head_bytes, defaults.http.max_head_bytes);
  EXPECT_EQ(s.http.max_header_lines, defaults.http.max_header_lines);
  EXPECT_EQ(s.http.min_body_rate_bytes_s, defaults.http.min_body_rate_bytes_s);
  EXPECT_EQ(s.http.max_pending_body_bytes, defaults.http.max_pending_body_bytes);
  EXPECT_EQ(s.http.listen_backlog, defaults.http.listen_backlog);
  EXPECT_EQ(s.ws.max_connections, defaults.ws.max_connections);
  EXPECT_EQ(s.ws.max_handshakes_per_address, defaults.ws.max_handshakes_per_address);
  EXPECT_EQ(s.ws.handshake_timeout_s, defaults.ws.handshake_timeout_s);
  EXPECT_EQ(s.ws.max_live_message_bytes, defaults.ws.max_live_message_bytes);
  EXPECT_EQ(s.ws.max_subscribe_tags, defaults.ws.max_subscribe_tags);
  EXPECT_DOUBLE_EQ(s.limits.max_future_s, defaults.limits.max_future_s);
  EXPECT_GT(defaults.limits.max_future_s, 0.0);
}

TEST(Settings, KeysOverrideTheDefaults) {
  Settings s;
  const core::Status status = ParseSettings(
      R"({"tokens":{"ingest":"i","read":"r"},"twr_formula":"sds","twr_window_ms":80,
          "solver":{"loss":"huber","rejection":"ransac"},"strict_tags":true,
          "http":{"threads":4},"limits":{"max_reports_per_body":5},"cors_origins":["*"],
          "checkpoint_pages":0,"tracker":{"range_offset":false},"_comment":"ignored"})",
      &s);
  ASSERT_TRUE(status.ok()) << status.message();
  EXPECT_EQ(s.tokens.ingest, "i");
  EXPECT_EQ(s.tokens.read, "r");
  EXPECT_EQ(s.engine.twr_formula, core::TwrFormula::kSymmetric);
  EXPECT_DOUBLE_EQ(s.engine.twr_window, 0.08);
  EXPECT_EQ(s.engine.solver.loss, core::RobustLoss::kHuber);
  EXPECT_EQ(s.engine.solver.rejection, core::OutlierRejection::kRansac);
  EXPECT_TRUE(s.engine.strict_tags);
  EXPECT_EQ(s.http.threads, 4);
  EXPECT_EQ(s.limits.max_reports, 5u);
  EXPECT_EQ(s.cors_origins.size(), 1u);
  EXPECT_EQ(s.checkpoint_pages, 0);  // SQLite's own auto-checkpoint
  EXPECT_TRUE(Settings().engine.range_offset);
  EXPECT_FALSE(s.engine.range_offset);
}

TEST(Settings, TheOnlineCalibrationIsOffByDefaultAndItsKeysAreRead) {
  Settings s;
  ASSERT_TRUE(LoadSettingsFile(testing::SourceFile("config/server.json"), &s).ok());
  EXPECT_FALSE(s.engine.calibration.apply);
  EXPECT_DOUBLE_EQ(s.engine.calibration.time_constant_s,
                   core::OnlineCalibrationOptions().time_constant_s);
  const core::Status ok = ParseSettings(
      R"({"calibration": {"apply": true, "time_constant_s": 60, "min_samples": 10, "gate_m": 0.3,
          "history_interval_s": 5, "history_len": 10}})",
      &s);
  ASSERT_TRUE(ok.ok()) << ok.message();
  EXPECT_TRUE(s.engine.calibration.apply);
  EXPECT_DOUBLE_EQ(s.engine.calibration.time_constant_s, 60.0);
  EXPECT_EQ(s.engine.calibration.min_samples, 10);
  EXPECT_DOUBLE_EQ(s.engine.calibration.gate_m, 0.3);
  EXPECT_EQ(s.engine.calibration.history_len, 10);
  Settings t;
  const core::Status bad = ParseSettings(R"({"calibration": {"gate_m": -1}})", &t);
  ASSERT_FALSE(bad.ok());
  EXPECT_NE(bad.message().find("calibration.gate_m"), std::string::npos) << bad.message();
  const core::Status typo = ParseSettings(R"({"calibration": {"aply": true}})", &t);
  EXPECT_EQ(typo.message(), "settings: calibration.aply: unknown key (see config/server.md)");
}

TEST(Settings, AnUnknownKeyIsRefusedNamingItsPath) {
  Settings s;
  core::Status status = ParseSettings(R"({"flush_interval":100})", &s);
  EXPECT_EQ(status.message(), "settings: flush_interval: unknown key (see config/server.md)");
  status = ParseSettings(R"({"solver":{"los":"huber"}})", &s);
  EXPECT_EQ(status.message(), "settings: solver.los: unknown key (see config/server.md)");
}

TEST(Settings, ABadValueIsRefusedNamingItsKeyAndLeavesTheSettingsUnchanged) {
  Settings s;
  core::Status status = ParseSettings(R"({"batch_rows":10,"twr_formula":"fast"})", &s);
  EXPECT_EQ(status.message(), "settings: twr_formula: expected one of ads, sds, ss");
  EXPECT_EQ(s.batch_rows, Settings().batch_rows);
  status = ParseSettings(R"({"http":{"threads":0}})", &s);
  EXPECT_EQ(status.message(), "settings: http.threads: expected an integer in [1, 1024]");
  status = ParseSettings(R"({"tracker":{"range_offset":1}})", &s);
  EXPECT_EQ(status.message(), "settings: tracker.range_offset: expected true or false");
  status = ParseSettings(R"({"tokens":{"read":5}})", &s);
  EXPECT_EQ(status.message(), "settings: tokens.read: expected a string");
  EXPECT_FALSE(ParseSettings("{", &s).ok());
  EXPECT_FALSE(ParseSettings("[]", &s).ok());
}

TEST(Settings, ProximityAndOmloxKeysAreReadAndCheckedByName) {
  Settings s;
  ASSERT_TRUE(ParseSettings(R"({"proximity":{"distance_m":2.5,"hysteresis_m":0.75,"timeout_s":1},
                                "omlox":{"omit_subscription_id":true}})",
                            &s)
                  .ok());
  EXPECT_EQ(s.engine.proximity.distance, 2.5);
  EXPECT_EQ(s.engine.proximity.hysteresis, 0.75);
  EXPECT_EQ(s.engine.proximity.timeout, 1.0);
  EXPECT_TRUE(s.omlox.omit_subscription_id);
  EXPECT_EQ(ParseSettings(R"({"proximity":{"distance_m":-1}})", &s).message(),
            "settings: proximity.distance_m: expected a number in [0, 1000]");
  EXPECT_EQ(ParseSettings(R"({"omlox":{"omit_sid":true}})", &s).message(),
            "settings: omlox.omit_sid: unknown key (see config/server.md)");
  EXPECT_EQ(s.engine.proximity.distance, 2.5);  // unchanged by the refused ones
}

TEST(Settings, AMissingFileIsNamed) {
  Settings s;
  const core::Status status = LoadSettingsFile("/nonexistent/server.json", &s);
  EXPECT_NE(status.message().find("/nonexistent/server.json"), std::string::npos);
}

}  // namespace
}  // namespace rtls::server
