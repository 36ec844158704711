#include "server/settings.h"

#include <cmath>
#include <fstream>
#include <limits>
#include <nlohmann/json.hpp>
#include <set>
#include <sstream>
#include <utility>

#include "core/fix_json.h"

namespace rtls::server {
namespace {

using nlohmann::json;

// Reads the keys of one JSON object, remembering which were read so that the rest can be refused.
// The first error wins; later reads are no-ops.
class ObjectReader {
 public:
  ObjectReader(const json& obj, std::string prefix, std::string* error)
      : obj_(obj), prefix_(std::move(prefix)), error_(error) {}

  bool Has(const char* key) const { return obj_.contains(key); }

  // A nested object; nullptr (and no error) when absent.
  const json* Object(const char* key) {
    const json* v = Find(key);
    if (v == nullptr) return nullptr;
    if (!v->is_object()) {
      Fail(key, "expected an object");
      return nullptr;
    }
    return v;
  }

  void Bool(const char* key, bool* out) {
    const json* v = Find(key);
    if (v == nullptr) return;
    if (!v->is_boolean()) return Fail(key, "expected true or false");
    *out = v->get<bool>();
  }

  void String(const char* key, std::string* out) {
    const json* v = Find(key);
    if (v == nullptr) return;
    if (!v->is_string()) return Fail(key, "expected a string");
    *out = v->get<std::string>();
  }

  void Number(const char* key, double min, double max, double* out) {
    const json* v = Find(key);
    if (v == nullptr) return;
    if (!v->is_number() || !std::isfinite(v->get<double>())) return Fail(key, "expected a number");
    const double d = v->get<double>();
    if (d < min || d > max)
      return Fail(key, "expected a number in [" + Num(min) + ", " + Num(max) + "]");
    *out = d;
  }

  template <typename Int>
  void Integer(const char* key, std::int64_t min, std::int64_t max, Int* out) {
    const json* v = Find(key);
    if (v == nullptr) return;
    if (!v->is_number_integer()) return Fail(key, "expected an integer");
    const std::int64_t i = v->get<std::int64_t>();
    if (i < min || i > max) {
      return Fail(
          key, "expected an integer in [" + std::to_string(min) + ", " + std::to_string(max) + "]");
    }
    *out = static_cast<Int>(i);
  }

  template <typename Enum>
  void Choice(const char* key, const std::vector<std::pair<const char*, Enum>>& choices,
              Enum* out) {
    const json* v = Find(key);
    if (v == nullptr) return;
    std::string names;
    for (const auto& [name, value] : choices) {
      if (v->is_string() && v->get<std::string>() == name) {
        *out = value;
        return;
      }
      names += (names.empty() ? "" : ", ") + std::string(name);
    }
    Fail(key, "expected one of " + names);
  }

  void StringList(const char* key, std::vector<std::string>* out) {
    const json* v = Find(key);
    if (v == nullptr) return;
    if (!v->is_array()) return Fail(key, "expected an array of strings");
    std::vector<std::string> list;
    for (std::size_t i = 0; i < v->size(); ++i) {
      if (!(*v)[i].is_string()) {
        return Fail((std::string(key) + "[" + std::to_string(i) + "]").c_str(),
                    "expected a string");
      }
      list.push_back((*v)[i].get<std::string>());
    }
    *out = std::move(list);
  }

  // Refuses every key that was not read (keys starting with "_" are comments).
  void RefuseUnknown() {
    for (auto it = obj_.begin(); it != obj_.end(); ++it) {
      if (!it.key().empty() && it.key()[0] == '_') continue;
      if (read_.count(it.key()) == 0) Fail(it.key().c_str(), "unknown key (see config/server.md)");
    }
  }

  std::string Path(const char* key) const { return prefix_.empty() ? key : prefix_ + "." + key; }

 private:
  const json* Find(const char* key) {
    read_.insert(key);
    const auto it = obj_.find(key);
    if (it == obj_.end() || !error_->empty()) return nullptr;
    return &*it;
  }

  void Fail(const char* key, const std::string& reason) {
    if (error_->empty()) *error_ = "settings: " + Path(key) + ": " + reason;
  }

  static std::string Num(double v) {
    std::string s;
    core::AppendJsonNumber(v, &s);
    return s;
  }

  const json& obj_;
  std::string prefix_;
  std::string* error_;
  std::set<std::string> read_;
};

constexpr std::int64_t kBig = std::numeric_limits<std::int32_t>::max();

void ReadSolver(const json& obj, std::string* error, core::SolverOptions* s) {
  ObjectReader r(obj, "solver", error);
  r.Integer("max_iterations", 1, 1000, &s->max_iterations);
  r.Number("step_tolerance_m", 0.0, 1.0, &s->step_tolerance);
  r.Choice<core::RobustLoss>("loss",
                             {{"none", core::RobustLoss::kNone},
                              {"huber", core::RobustLoss::kHuber},
                              {"cauchy", core::RobustLoss::kCauchy}},
                             &s->loss);
  r.Number("loss_scale_sigma", 0.01, 100.0, &s->loss_scale);
  r.Choice<core::OutlierRejection>("rejection",
                                   {{"none", core::OutlierRejection::kNone},
                                    {"enumerate", core::OutlierRejection::kEnumerate},
                                    {"ransac", core::OutlierRejection::kRansac},
                                    {"auto", core::OutlierRejection::kAuto}},
                                   &s->rejection);
  r.Number("outlier_sigma", 0.1, 100.0, &s->outlier_sigma);
  r.Integer("max_rejected", -1, core::kMaxAnchorsPerEpoch, &s->max_rejected);
  r.Number("coverage_margin_m", 0.0, 1e6, &s->coverage_margin);
  r.Integer("seed", 0, std::numeric_limits<std::int64_t>::max(), &s->seed);
  r.RefuseUnknown();
}

void ReadAll(const json& doc, std::string* error, Settings* s) {
  ObjectReader r(doc, "", error);
  if (const json* tokens = r.Object("tokens")) {
    ObjectReader t(*tokens, "tokens", error);
    t.String("ingest", &s->tokens.ingest);
    t.String("read", &s->tokens.read);
    t.String("admin", &s->tokens.admin);
    t.RefuseUnknown();
  }
  r.Integer("flush_interval_ms", 1, 600000, &s->flush_interval_ms);
  r.Integer("batch_rows", 1, 1000000, &s->batch_rows);
  r.Integer("engine_queue_capacity", 1, 100000000, &s->engine_queue_capacity);
  r.Integer("writer_queue_capacity", 1, 100000000, &s->writer_queue_capacity);
  r.Integer("tick_interval_ms", 1, 10000, &s->tick_interval_ms);
  r.Choice<core::TwrFormula>("twr_formula",
                             {{"ads", core::TwrFormula::kAsymmetric},
                              {"sds", core::TwrFormula::kSymmetric},
                              {"ss", core::TwrFormula::kSingleSided}},
                             &s->engine.twr_formula);
  double twr_window_ms = s->engine.twr_window * 1000.0;
  r.Number("twr_window_ms", 0.0, 60000.0, &twr_window_ms);
  s->engine.twr_window = twr_window_ms / 1000.0;
  if (const json* solver = r.Object("solver")) ReadSolver(*solver, error, &s->engine.solver);
  r.Bool("tracking", &s->engine.tracking);
  if (const json* tracker = r.Object("tracker")) {
    ObjectReader t(*tracker, "tracker", error);
    t.Number("accel_sigma_mps2", 0.001, 100.0, &s->engine.tracker.accel_sigma);
    t.Number("max_speed_mps", 0.01, 1000.0, &s->engine.tracker.max_speed);
    t.Number("max_gap_s", 0.01, 3600.0, &s->engine.tracker.max_gap);
    t.Bool("range_offset", &s->engine.range_offset);
    t.RefuseUnknown();
  }
  r.Bool("lane_constraint", &s->engine.lane_constraint);
  r.Bool("strict_tags", &s->engine.strict_tags);
  r.Number("zone_margin_m", 0.0, 100.0, &s->engine.zone_margin);
  r.Number("live_window_s", 1.0, 86400.0, &s->engine.live_window);
  if (const json* prediction = r.Object("prediction")) {
    ObjectReader p(*prediction, "prediction", error);
    p.Number("max_range_m", 0.1, 100000.0, &s->engine.prediction.max_range);
    p.Integer("max_links", 0, 1024, &s->engine.prediction.max_links);
    p.Bool("line_of_sight", &s->engine.prediction.line_of_sight);
    p.RefuseUnknown();
  }
  if (const json* proximity = r.Object("proximity")) {
    ObjectReader p(*proximity, "proximity", error);
    core::ProximityOptions& o = s->engine.proximity;
    p.Number("distance_m", 0.0, 1000.0, &o.distance);
    p.Number("hysteresis_m", 0.0, 1000.0, &o.hysteresis);
    p.Number("contact_distance_m", 0.0, 1000.0, &o.contact_distance);
    p.Number("timeout_s", 0.01, 3600.0, &o.timeout);
    p.RefuseUnknown();
  }
  if (const json* omlox = r.Object("omlox")) {
    ObjectReader o(*omlox, "omlox", error);
    o.Bool("omit_subscription_id", &s->omlox.omit_subscription_id);
    o.RefuseUnknown();
  }
  if (const json* calibration = r.Object("calibration")) {
    ObjectReader c(*calibration, "calibration", error);
    core::OnlineCalibrationOptions& o = s->engine.calibration;
    c.Bool("apply", &o.apply);
    c.Number("time_constant_s", 1.0, 1e7, &o.time_constant_s);
    c.Integer("min_samples", 1, 100000000, &o.min_samples);
    c.Number("gate_m", 0.001, 100.0, &o.gate_m);
    c.Number("history_interval_s", 1.0, 1e6, &o.history_interval_s);
    c.Integer("history_len", 0, 100000, &o.history_len);
    c.RefuseUnknown();
  }
  r.Number("retention_days", 0.0, 36500.0, &s->retention_days);
  r.Bool("store_raw_reports", &s->store_raw_reports);
  r.Integer("chunk_fixes", 1, 4096, &s->chunk_fixes);
  r.Number("chunk_max_age_s", 0.0, 3600.0, &s->chunk_max_age_s);
  r.Integer("checkpoint_pages", 0, 1 << 20, &s->checkpoint_pages);
  bool store_fix_json = false;  // no effect since schema v4 (every fix's text is stored); accepted
  r.Bool("store_fix_json", &store_fix_json);
  if (const json* http = r.Object("http")) {
    ObjectReader h(*http, "http", error);
    h.Integer("threads", 1, 1024, &s->http.threads);
    h.Integer("max_threads", 1, 4096, &s->http.max_threads);
    h.Integer("max_connections", 1, 100000, &s->http.max_connections);
    h.Integer("keep_alive_timeout_s", 1, 3600, &s->http.keep_alive_timeout_s);
    h.Integer("keep_alive_max_count", 1, 1000000, &s->http.keep_alive_max_count);
    h.Integer("read_timeout_s", 1, 3600, &s->http.read_timeout_s);
    h.Integer("write_timeout_s", 1, 3600, &s->http.write_timeout_s);
    h.String("bind", &s->http.bind);
    h.Integer("max_head_bytes", 1024, 1 << 24, &s->http.max_head_bytes);
    h.Integer("max_header_lines", 8, 10000, &s->http.max_header_lines);
    h.Integer("min_body_rate_bytes_s", 1, kBig, &s->http.min_body_rate_bytes_s);
    h.Integer("max_pending_body_bytes", 1024, std::numeric_limits<std::int64_t>::max(),
              &s->http.max_pending_body_bytes);
    h.Integer("listen_backlog", 1, 65535, &s->http.listen_backlog);
    h.Integer("max_exports", 1, 4096, &s->http.max_exports);
    h.StringList("allowed_hosts", &s->http.allowed_hosts);
    h.RefuseUnknown();
  }
  if (const json* ws = r.Object("ws")) {
    ObjectReader w(*ws, "ws", error);
    w.Integer("threads", 1, 64, &s->ws.threads);
    w.Integer("send_queue_messages", 1, 1000000, &s->ws.send_queue_messages);
    w.Integer("send_queue_bytes", 1024, kBig, &s->ws.send_queue_bytes);
    w.Integer("batch_ms", 1, 10000, &s->ws.batch_ms);
    w.Integer("ping_interval_s", 1, 3600, &s->ws.ping_interval_s);
    w.Integer("max_connections", 1, 100000, &s->ws.max_connections);
    w.Integer("max_handshakes_per_address", 1, 100000, &s->ws.max_handshakes_per_address);
    w.Integer("handshake_timeout_s", 1, 60, &s->ws.handshake_timeout_s);
    w.Integer("max_live_message_bytes", 256, kBig, &s->ws.max_live_message_bytes);
    w.Integer("max_subscribe_tags", 1, 1000000, &s->ws.max_subscribe_tags);
    w.Integer("ingest_threads", 1, 64, &s->ws.ingest_threads);
    w.Integer("ingest_queue_bytes", 1024, kBig, &s->ws.ingest_queue_bytes);
    w.RefuseUnknown();
  }
  if (const json* limits = r.Object("limits")) {
    ObjectReader l(*limits, "limits", error);
    l.Integer("max_body_bytes", 1, kBig, &s->limits.max_body_bytes);
    l.Integer("max_reports_per_body", 1, kBig, &s->limits.max_reports);
    l.Integer("max_entries_per_report", 1, core::kMaxAnchorsPerEpoch, &s->limits.max_entries);
    l.Integer("max_depth", 4, 1000, &s->limits.max_depth);
    l.Integer("max_values_per_report", 16, kBig, &s->limits.max_values_per_report);
    l.Number("max_distance_m", 1.0, 1e6, &s->limits.max_distance_m);
    l.Number("max_future_s", 0.0, 1e9, &s->limits.max_future_s);
    l.Number("max_past_s", 0.0, 1e10, &s->limits.max_past_s);
    l.RefuseUnknown();
  }
  r.StringList("cors_origins", &s->cors_origins);
  r.String("web_root", &s->web_root);
  if (const json* sim = r.Object("simulate")) {
    ObjectReader m(*sim, "simulate", error);
    m.Number("rate_hz", 0.01, 1000.0, &s->simulate.rate_hz);
    m.Number("item_rate_hz", 0.001, 1000.0, &s->simulate.item_rate_hz);
    m.Number("reference_rate_hz", 0.001, 1000.0, &s->simulate.reference_rate_hz);
    m.Integer("max_queue_depth", 1, 100000000, &s->simulate.max_queue_depth);
    m.Integer("seed", 0, std::numeric_limits<std::int64_t>::max(), &s->simulate.seed);
    m.RefuseUnknown();
  }
  if (const json* b = r.Object("bus")) {
    ObjectReader m(*b, "bus", error);
    m.Integer("shards", 1, 1024, &s->bus.shards);
    m.Integer("replicas", 1, 5, &s->bus.replicas);
    m.Number("ack_wait_s", 1.0, 3600.0, &s->bus.ack_wait_s);
    m.Number("max_age_s", 60.0, 1e8, &s->bus.max_age_s);
    m.Integer("fetch_batch", 1, 10000, &s->bus.fetch_batch);
    m.Number("lease_ttl_s", 1.0, 600.0, &s->bus.lease_ttl_s);
    m.RefuseUnknown();
  }
  if (const json* an = r.Object("anchors")) {
    ObjectReader a(*an, "anchors", error);
    core::AnchorHealthOptions& h = s->anchors.health;
    a.Number("window_s", 1.0, 86400.0, &h.window_s);
    a.Number("silent_after_s", 0.1, 86400.0, &h.silent_after_s);
    a.Number("suspect_rejected_share", 0.01, 1.0, &h.suspect_rejected_share);
    a.Integer("min_fixes", 1, 1000000, &h.min_fixes);
    a.Number("bias_threshold_m", 0.001, 100.0, &h.bias_threshold);
    a.Integer("min_bias_samples", 1, 1000000, &h.min_bias_samples);
    a.Number("residual_threshold_m", 0.001, 100.0, &h.residual_threshold);
    a.Integer("min_residuals", 1, 1000000, &h.min_residuals);
    a.Number("drift_window_s", 1.0, 864000.0, &h.drift_window_s);
    a.Number("evaluate_interval_s", 0.05, 3600.0, &s->anchors.evaluate_interval_s);
    a.String("webhook_url", &s->anchors.webhook_url);
    a.Integer("webhook_timeout_ms", 1, 600000, &s->anchors.webhook_timeout_ms);
    a.Integer("webhook_retries", 0, 100, &s->anchors.webhook_retries);
    a.Integer("webhook_queue", 1, 1000000, &s->anchors.webhook_queue);
    a.Number("survey_range_sigma_m", 0.0001, 10.0, &s->anchors.survey_range_sigma);
    a.Number("survey_height_prior_sigma_m", 0.0, 100.0, &s->anchors.survey_height_prior_sigma);
    a.Number("survey_gate_m", 0.0, 1000.0, &s->anchors.survey_gate_m);
    std::string why;
    if (error->empty() && !h.Valid(&why)) *error = "settings: anchors." + why;
    if (error->empty() && !s->anchors.webhook_url.empty() &&
        s->anchors.webhook_url.rfind("http://", 0) != 0) {
      *error = "settings: anchors.webhook_url: expected http://host[:port]/path";
    }
    a.RefuseUnknown();
  }
  r.RefuseUnknown();
}

}  // namespace

core::Status ParseSettings(std::string_view json_text, Settings* settings) {
  const json doc = json::parse(json_text.begin(), json_text.end(), nullptr, false);
  if (doc.is_discarded()) return core::Status::Error("settings: not valid JSON");
  if (!doc.is_object()) return core::Status::Error("settings: expected a JSON object");
  Settings parsed = *settings;
  std::string error;
  ReadAll(doc, &error, &parsed);
  if (!error.empty()) return core::Status::Error(error);
  *settings = std::move(parsed);
  return core::Status::Ok();
}

core::Status LoadSettingsFile(const std::string& path, Settings* settings) {
  std::ifstream in(path, std::ios::binary);
  if (!in) return core::Status::Error(path + ": cannot open the settings file");
  std::stringstream text;
  text << in.rdbuf();
  const core::Status status = ParseSettings(text.str(), settings);
  if (!status.ok()) return core::Status::Error(path + ": " + status.message());
  return status;
}

std::string SolverOptionsJson(const core::SolverOptions& s) {
  static const char* const kLoss[] = {"none", "huber", "cauchy"};
  static const char* const kRejection[] = {"none", "enumerate", "ransac", "auto"};
  json j = {{"max_iterations", s.max_iterations},
            {"step_tolerance_m", s.step_tolerance},
            {"loss", kLoss[static_cast<int>(s.loss)]},
            {"loss_scale_sigma", s.loss_scale},
            {"rejection", kRejection[static_cast<int>(s.rejection)]},
            {"outlier_sigma", s.outlier_sigma},
            {"max_rejected", s.max_rejected},
            {"coverage_margin_m", s.coverage_margin},
            {"seed", s.seed}};
  return j.dump();
}

}  // namespace rtls::server
