#include "server/anchor_routes.h"

#include <algorithm>
#include <cctype>
#include <chrono>
#include <cmath>
#include <condition_variable>
#include <cstdio>
#include <deque>
#include <memory>
#include <mutex>
#include <nlohmann/json.hpp>
#include <thread>
#include <unordered_map>
#include <utility>

#include "core/anchor_health.h"
#include "core/batch/anchor_survey.h"
#include "core/engine.h"
#include "core/fix_json.h"
#include "db/anchor_range_store.h"
#include "db/calibration_store.h"
#include "db/error.h"
#include "db/wall_clock.h"
#include "server/codec.h"
#include "server/pipeline.h"
#include "server/routes.h"

namespace rtls::server {
namespace {

using OrderedJson = nlohmann::ordered_json;

OrderedJson Point(const core::Vec3& p) { return OrderedJson::array({p.x(), p.y(), p.z()}); }

// Rounded to 0.1 mm (positions) so that answers read cleanly; NaN never reaches here.
double Mm(double v) { return std::round(v * 1e4) / 1e4; }
OrderedJson PointMm(const core::Vec3& p) {
  return OrderedJson::array({Mm(p.x()), Mm(p.y()), Mm(p.z())});
}

// An anchor's online calibration (core/online_calibration.h): the learnt bias, its history.
OrderedJson CalibrationJson(const core::AnchorBiasEstimate& e) {
  OrderedJson c;
  c["bias"] = Mm(e.bias);
  c["sigma"] = Mm(e.sigma);
  c["samples"] = e.samples;
  c["gated"] = e.gated;
  c["applied"] = e.applied;
  c["last_t"] = e.last_t >= 0.0 ? OrderedJson(e.last_t) : OrderedJson(nullptr);
  OrderedJson history = OrderedJson::array();
  for (const core::CalibrationPoint& p : e.history) {
    history.push_back(
        {{"t", p.t}, {"bias", Mm(p.bias)}, {"sigma", Mm(p.sigma)}, {"samples", p.samples}});
  }
  c["history"] = std::move(history);
  return c;
}

std::string EventJson(const core::AnchorHealthEvent& e) {
  OrderedJson j;
  j["type"] = "anchor";
  j["anchor"] = e.anchor;
  j["state"] = core::AnchorStateName(e.state);
  j["reason"] = e.reason;
  j["t"] = e.t;
  return j.dump();
}

// http://host[:port]/path -> host, port, path; false when it is not one.
bool SplitUrl(const std::string& url, std::string* host, int* port, std::string* path) {
  const std::string prefix = "http://";
  if (url.rfind(prefix, 0) != 0) return false;
  const std::string rest = url.substr(prefix.size());
  const std::size_t slash = rest.find('/');
  const std::string authority = rest.substr(0, slash);
  *path = slash == std::string::npos ? "/" : rest.substr(slash);
  const std::size_t colon = authority.rfind(':');
  *host = authority.substr(0, colon);
  *port = 80;
  if (colon != std::string::npos) {
    try {
      *port = std::stoi(authority.substr(colon + 1));
    } catch (...) {
      return false;
    }
  }
  return !host->empty() && *port > 0 && *port < 65536;
}

}  // namespace

struct AnchorService::Impl {
  Impl(core::Site s, AnchorSettings a, const std::string& db_path)
      : settings(std::move(a)),
        store(db_path.empty() ? nullptr : std::make_unique<db::AnchorRangeStore>(db_path)),
        calibration_store(db_path.empty() ? nullptr
                                          : std::make_unique<db::CalibrationStore>(db_path)),
        health(s, settings.health),
        site(std::make_shared<const core::Site>(std::move(s))) {}

  const AnchorSettings settings;
  std::unique_ptr<db::AnchorRangeStore> store;  // null: the track store keeps none (PostgreSQL)
  std::unique_ptr<db::CalibrationStore> calibration_store;  // null likewise
  Pipeline* pipeline = nullptr;                             // AttachPipeline's
  int restored = 0;
  bool started = false, saved_at_stop = false;
  // The engine whose site was last compared with `site` (Observe), and whether they matched.
  const core::Engine* checked_engine = nullptr;
  bool engine_matches = false;

  std::mutex mu;  // health, site and last
  core::AnchorHealth health;
  std::shared_ptr<const core::Site> site;  // replaced whole by SetSite
  std::vector<core::AnchorHealthReport> last;
  double last_t = 0.0;

  std::function<void(std::string)> publish;
  std::mutex thread_mu;
  std::condition_variable cv;
  bool stopping = false;
  std::thread evaluator;
  std::thread webhook;
  std::deque<std::string> webhook_queue;
  std::int64_t webhook_sent = 0, webhook_failed = 0, webhook_dropped = 0;

  void Evaluate(double now) {
    std::vector<core::AnchorHealthEvent> events;
    {
      std::lock_guard<std::mutex> lock(mu);
      last = health.Evaluate(now, &events);
      last_t = now;
    }
    for (const auto& e : events) {
      std::string json = EventJson(e);
      if (!settings.webhook_url.empty()) {
        std::lock_guard<std::mutex> lock(thread_mu);
        webhook_queue.push_back(json);
        while (webhook_queue.size() > settings.webhook_queue) {
          webhook_queue.pop_front();
          ++webhook_dropped;
        }
        cv.notify_all();
      }
      if (publish) publish(std::move(json));
    }
  }

  void EvaluateLoop() {
    const auto interval = std::chrono::duration<double>(settings.evaluate_interval_s);
    auto next_save = std::chrono::steady_clock::now() +
                     std::chrono::duration_cast<std::chrono::steady_clock::duration>(
                         std::chrono::duration<double>(kCalibrationSaveS));
    std::unique_lock<std::mutex> lock(thread_mu);
    while (!cv.wait_for(lock, interval, [this] { return stopping; })) {
      lock.unlock();
      Evaluate(db::WallClockNow());
      if (std::chrono::steady_clock::now() >= next_save) {
        Save();
        next_save += std::chrono::duration_cast<std::chrono::steady_clock::duration>(
            std::chrono::duration<double>(kCalibrationSaveS));
      }
      lock.lock();
    }
  }

  // The engine's calibration into the store; false when not kept or the engine did not answer.
  bool Save() {
    if (pipeline == nullptr || calibration_store == nullptr) return false;
    const auto saved = pipeline->Query<std::vector<core::SavedAnchorCalibration>>(
        [](const core::Engine& engine) { return engine.SaveCalibration(); },
        std::chrono::milliseconds(2000));
    if (!saved) return false;
    try {
      calibration_store->Save(*saved);
    } catch (const db::DbError& e) {
      std::fprintf(stderr, "rtls-server: calibration not saved: %s\n", e.what());
      return false;
    }
    return true;
  }

  void WebhookLoop() {
    std::string host, path;
    int port = 80;
    if (!SplitUrl(settings.webhook_url, &host, &port, &path)) return;
    httplib::Client client(host, port);
    const int ms = settings.webhook_timeout_ms;
    client.set_connection_timeout(ms / 1000, (ms % 1000) * 1000);
    client.set_read_timeout(ms / 1000, (ms % 1000) * 1000);
    client.set_write_timeout(ms / 1000, (ms % 1000) * 1000);
    std::unique_lock<std::mutex> lock(thread_mu);
    while (true) {
      cv.wait(lock, [this] { return stopping || !webhook_queue.empty(); });
      if (stopping) return;
      const std::string body = webhook_queue.front();
      webhook_queue.pop_front();
      bool sent = false;
      for (int attempt = 0; attempt <= settings.webhook_retries && !sent; ++attempt) {
        if (attempt > 0) {
          const auto backoff = std::chrono::seconds(1 << std::min(attempt - 1, 5));
          if (cv.wait_for(lock, backoff, [this] { return stopping; })) return;
        }
        lock.unlock();
        const auto res = client.Post(path, body, "application/json");
        sent = res && res->status >= 200 && res->status < 300;
        lock.lock();
      }
      ++(sent ? webhook_sent : webhook_failed);
    }
  }
};

AnchorService::AnchorService(core::Site site, AnchorSettings settings, const std::string& db_path)
    : impl_(std::make_unique<Impl>(std::move(site), std::move(settings), db_path)) {}

AnchorService::~AnchorService() { Stop(); }

void AnchorService::AttachPipeline(Pipeline* pipeline) {
  Impl& s = *impl_;
  s.pipeline = pipeline;
  if (s.calibration_store != nullptr) {
    try {
      s.restored = pipeline->RestoreCalibration(s.calibration_store->Load());
    } catch (const db::DbError& e) {
      std::fprintf(stderr, "rtls-server: calibration not restored: %s\n", e.what());
    }
  }
  pipeline->SetMeasurementObserver(
      [this](const core::Measurement& m, const core::Fix* f, std::size_t n, double recv,
             const core::Engine& engine) { Observe(m, f, n, recv, &engine); });
}

bool AnchorService::SaveCalibration() { return impl_->Save(); }

int AnchorService::restored_calibrations() const { return impl_->restored; }

void AnchorService::Start(std::function<void(std::string)> publish) {
  Impl& s = *impl_;
  s.started = true;
  s.publish = std::move(publish);
  s.evaluator = std::thread([&s] { s.EvaluateLoop(); });
  if (!s.settings.webhook_url.empty()) s.webhook = std::thread([&s] { s.WebhookLoop(); });
}

void AnchorService::Stop() {
  Impl& s = *impl_;
  {
    std::lock_guard<std::mutex> lock(s.thread_mu);
    s.stopping = true;
  }
  s.cv.notify_all();
  if (s.evaluator.joinable()) s.evaluator.join();
  if (s.webhook.joinable()) s.webhook.join();
  // Once, while the pipeline still runs (the server stops this before it).
  if (s.started && !s.saved_at_stop) {
    s.saved_at_stop = true;
    s.Save();
  }
}

core::Status AnchorService::AddRanges(const std::vector<core::AnchorRangeReport>& reports,
                                      double recv) {
  try {
    if (impl_->store == nullptr) {
      return core::Status::Error(
          "anchor_ranges: not stored: this server's store (PostgreSQL) keeps no anchor ranges yet");
    }
    impl_->store->Append(reports, recv);
  } catch (const db::DbError& e) {
    return core::Status::Error(std::string("anchor_ranges: not stored: ") + e.what());
  }
  // An anchor that measured others is heard too.
  std::lock_guard<std::mutex> lock(impl_->mu);
  for (const auto& r : reports) {
    const int index = impl_->site->AnchorIndex(r.anchor);
    if (index >= 0) impl_->health.Heard(index, recv);
  }
  return core::Status::Ok();
}

void AnchorService::Observe(const core::Measurement& m, const core::Fix* fixes, std::size_t n,
                            double recv, const core::Engine* engine) {
  Impl& s = *impl_;
  std::lock_guard<std::mutex> lock(s.mu);
  // The engine's calibration is by its site's anchor order: used only while that is health's
  // (between a site change reaching the engine and reaching here, it is not).
  if (engine != s.checked_engine) {
    s.checked_engine = engine;
    const auto& mine = s.site->anchors;
    const auto& theirs = engine != nullptr ? engine->site().anchors : mine;
    s.engine_matches = engine != nullptr && theirs.size() == mine.size() &&
                       std::equal(mine.begin(), mine.end(), theirs.begin(),
                                  [](const core::Anchor& a, const core::Anchor& b) {
                                    return a.id == b.id && a.pos == b.pos && a.bias == b.bias;
                                  });
  }
  s.health.Observe(m, fixes, n, recv, s.engine_matches ? &engine->online_calibration() : nullptr);
}

void AnchorService::EvaluateNow(double now) { impl_->Evaluate(now); }

void AnchorService::SetSite(const core::Site& site) {
  std::lock_guard<std::mutex> lock(impl_->mu);
  impl_->health.Rebase(site);
  impl_->site = std::make_shared<const core::Site>(site);
  impl_->checked_engine = nullptr;  // compared again at the next Observe
  impl_->last.clear();              // the next answer evaluates the new anchors
}

AnchorAnswer AnchorService::AnchorsJson(const Calibration* calibration) {
  Impl& s = *impl_;
  std::vector<core::AnchorHealthReport> reports;
  std::shared_ptr<const core::Site> site;
  bool none = false;
  {
    std::lock_guard<std::mutex> lock(s.mu);
    none = s.last.empty();
  }
  if (none)
    s.Evaluate(db::WallClockNow());  // before the first evaluation tick (publishes its changes)
  {
    std::lock_guard<std::mutex> lock(s.mu);
    reports = s.last;
    site = s.site;
  }
  OrderedJson out = OrderedJson::array();
  for (std::size_t j = 0; j < site->anchors.size() && j < reports.size(); ++j) {
    const core::Anchor& a = site->anchors[j];
    const core::AnchorHealthReport& r = reports[j];
    OrderedJson h;
    h["state"] = core::AnchorStateName(r.state);
    h["reports_per_s"] = r.reports_per_s;
    h["rejected_share"] = r.rejected_share;
    h["residual_mean"] = r.residual_mean;
    h["bias"] = r.bias;
    h["last_heard"] = r.last_heard >= 0.0 ? OrderedJson(r.last_heard) : OrderedJson(nullptr);
    // Beyond the contract: why, and the counts behind the figures.
    h["reason"] = r.reason;
    h["fixes"] = r.fixes;
    h["residual_drift"] = r.residual_drift;
    h["bias_samples"] = r.bias_samples;
    // Which ranges it was judged on: "calibrated" (the online calibration's bias applied to this
    // anchor: residual_mean and bias are after it) or "raw"; the raw bias and its drift either way.
    h["judged"] = r.calibrated ? "calibrated" : "raw";
    h["bias_raw"] = r.bias_raw;
    h["bias_drift"] = r.bias_drift;
    OrderedJson o;
    o["id"] = a.id;
    o["pos"] = Point(a.pos);
    if (a.surveyed) o["surveyed"] = true;
    o["health"] = std::move(h);
    if (calibration != nullptr) {
      const auto it = std::find_if(calibration->begin(), calibration->end(),
                                   [&a](const auto& entry) { return entry.first == a.id; });
      if (it != calibration->end()) o["calibration"] = CalibrationJson(it->second);
    }
    out.push_back(std::move(o));
  }
  return {200, out.dump()};
}

AnchorAnswer AnchorService::Survey(std::string_view body) {
  Impl& s = *impl_;
  std::shared_ptr<const core::Site> site;
  {
    std::lock_guard<std::mutex> lock(s.mu);
    site = s.site;
  }
  core::SurveyOptions options;
  options.range_sigma = s.settings.survey_range_sigma;
  options.height_prior_sigma = s.settings.survey_height_prior_sigma;
  options.gate = s.settings.survey_gate_m;
  double since = 0.0;
  bool empty_body = true;
  for (char c : body) empty_body = empty_body && std::isspace(static_cast<unsigned char>(c));
  if (!empty_body) {
    const nlohmann::json j = nlohmann::json::parse(body.begin(), body.end(), nullptr, false);
    if (j.is_discarded() || !j.is_object()) {
      return {400, ErrorJson("body: expected a JSON object (or nothing)", "invalid_body")};
    }
    for (auto it = j.begin(); it != j.end(); ++it) {
      const std::string& key = it.key();
      if (key == "since" || key == "height_prior_sigma") {
        if (!it->is_number() || !std::isfinite(it->get<double>()) || it->get<double>() < 0.0) {
          return {400, ErrorJson(key + ": expected a number >= 0", "invalid_body")};
        }
        (key == "since" ? since : options.height_prior_sigma) = it->get<double>();
      } else if (key == "delays") {
        if (!it->is_boolean())
          return {400, ErrorJson("delays: expected true or false", "invalid_body")};
        options.estimate_delays = it->get<bool>();
      } else if (key == "origin" || key == "axis" || key == "plane") {
        const int index = it->is_string() ? site->AnchorIndex(it->get<std::string>()) : -1;
        if (index < 0)
          return {400, ErrorJson(key + ": expected an anchor id of the site", "invalid_body")};
        (key == "origin" ? options.gauge.origin
         : key == "axis" ? options.gauge.axis
                         : options.gauge.plane) = index;
      } else {
        return {400,
                ErrorJson(
                    key + ": unknown key (since, origin, axis, plane, delays, height_prior_sigma)",
                    "invalid_body")};
      }
    }
  }
  std::vector<db::StoredAnchorRange> stored;
  try {
    if (s.store != nullptr) stored = s.store->Load(since);
  } catch (const db::DbError& e) {
    return {503, ErrorJson(std::string("anchor_ranges: cannot read: ") + e.what(), "storage")};
  }
  std::vector<core::AnchorRangeSample> samples;
  samples.reserve(stored.size());
  for (const auto& r : stored) {
    const int from = site->AnchorIndex(r.from), to = site->AnchorIndex(r.to);
    if (from >= 0 && to >= 0) samples.push_back({from, to, r.d});
  }
  if (samples.empty()) {
    return {
        409,
        ErrorJson("anchor_ranges: none stored for the site's anchors (send anchor_ranges reports "
                  "to POST /api/v1/reports first)",
                  "no_ranges")};
  }
  std::vector<core::Vec3> initial;
  std::vector<bool> fixed;
  for (const core::Anchor& a : site->anchors) {
    initial.push_back(a.pos);
    fixed.push_back(a.surveyed);
  }
  const core::AnchorSurvey out = core::SurveyAnchors(initial, fixed, samples, options);
  if (!out.ok()) {
    return {422, ErrorJson(out.message.empty() ? core::SolveStatusName(out.status) : out.message,
                           "survey_failed")};
  }
  OrderedJson answer;
  answer["status"] = "ok";
  answer["applied"] = false;
  answer["ranges_used"] = out.ranges_used;
  answer["ranges_gated"] = out.ranges_gated;
  answer["rms_before"] = out.rms_before;
  answer["rms_after"] = out.rms_after;
  answer["gauge"] = options.gauge.origin >= 0 ? "origin_axis_plane" : "surveyed";
  OrderedJson anchors = OrderedJson::array();
  core::Site proposed = *site;
  double max_change = 0.0;
  for (std::size_t j = 0; j < initial.size(); ++j) {
    const core::Vec3 change = out.pos[j] - initial[j];
    OrderedJson o;
    o["id"] = site->anchors[j].id;
    o["pos"] = PointMm(out.pos[j]);
    o["site_pos"] = Point(initial[j]);
    o["change"] = PointMm(change);
    o["moved"] = Mm(change.norm());
    o["sigma"] = PointMm(out.cov[j].diagonal().cwiseMax(0.0).cwiseSqrt());
    o["delay"] = Mm(out.delay[j]);
    o["delay_sigma"] = Mm(out.delay_sigma[j]);
    o["ranges"] = out.ranges_per_anchor[j];
    o["surveyed"] = static_cast<bool>(fixed[j]);
    anchors.push_back(std::move(o));
    max_change = std::max(max_change, change.norm());
    proposed.anchors[j].pos =
        core::Vec3(Mm(out.pos[j].x()), Mm(out.pos[j].y()), Mm(out.pos[j].z()));
  }
  answer["max_change"] = Mm(max_change);
  answer["anchors"] = std::move(anchors);
  OrderedJson pairs = OrderedJson::array();
  for (const auto& p : out.pairs) {
    OrderedJson o;
    o["a"] = site->anchors[static_cast<std::size_t>(p.a)].id;
    o["b"] = site->anchors[static_cast<std::size_t>(p.b)].id;
    o["n"] = p.n;
    o["before"] = p.before;
    o["after"] = p.after;
    pairs.push_back(std::move(o));
  }
  answer["pairs"] = std::move(pairs);
  // The site file with the proposed positions (biases as they were: a survey delay is the
  // anchor's share of an anchor-anchor link, not a tag link's bias). Write it to the file, or PUT
  // it, to apply.
  answer["site"] = OrderedJson::parse(core::SiteToJson(proposed));
  return {200, answer.dump()};
}

std::string AnchorService::MetricsText() {
  Impl& s = *impl_;
  std::vector<core::AnchorHealthReport> reports;
  std::int64_t sent = 0, failed = 0, dropped = 0;
  {
    std::lock_guard<std::mutex> lock(s.mu);
    reports = s.last;
  }
  {
    std::lock_guard<std::mutex> lock(s.thread_mu);
    sent = s.webhook_sent;
    failed = s.webhook_failed;
    dropped = s.webhook_dropped;
  }
  std::string out;
  const auto family = [&](const char* name, const char* help, auto value) {
    out += std::string("# HELP ") + name + " " + help + "\n# TYPE " + name + " gauge\n";
    for (const auto& r : reports) {
      out += std::string(name) + "{anchor=\"" + r.id + "\"} ";
      core::AppendJsonNumber(value(r), &out);
      out += "\n";
    }
  };
  using R = core::AnchorHealthReport;
  family("rtls_anchor_reports_per_second", "Ranges from the anchor per second (health window).",
         [](const R& r) { return r.reports_per_s; });
  family("rtls_anchor_rejected_share", "Share of the anchor's fixes that rejected it.",
         [](const R& r) { return r.rejected_share; });
  family("rtls_anchor_residual_mean_meters", "Mean range residual of the fixes that used it.",
         [](const R& r) { return r.residual_mean; });
  family("rtls_anchor_bias_meters", "Mean range bias seen by reference tags.",
         [](const R& r) { return r.bias; });
  family("rtls_anchor_last_heard_seconds", "Receive time the anchor was last heard (-1: never).",
         [](const R& r) { return r.last_heard; });
  family("rtls_anchor_state", "0 ok, 1 silent, 2 suspect.",
         [](const R& r) { return static_cast<double>(static_cast<int>(r.state)); });
  out +=
      "# HELP rtls_anchor_webhook_total Anchor events POSTed to the webhook, by result.\n"
      "# TYPE rtls_anchor_webhook_total counter\n";
  out += "rtls_anchor_webhook_total{result=\"sent\"} " + std::to_string(sent) + "\n";
  out += "rtls_anchor_webhook_total{result=\"failed\"} " + std::to_string(failed) + "\n";
  out += "rtls_anchor_webhook_total{result=\"dropped\"} " + std::to_string(dropped) + "\n";
  return out;
}

void RegisterAnchorRoutes(const RouteContext& rc) {
  AnchorService* service = rc.ctx->anchors;
  if (service == nullptr) return;
  Pipeline* pipeline = rc.ctx->pipeline;
  rc.svr->Get("/api/v1/anchors",
              [service, pipeline](const httplib::Request&, httplib::Response& res) {
                const auto calibration = pipeline->Query<AnchorService::Calibration>(
                    [](const core::Engine& engine) {
                      AnchorService::Calibration out;
                      const std::vector<core::AnchorBiasEstimate> all = engine.Calibration();
                      for (std::size_t j = 0; j < all.size(); ++j) {
                        out.emplace_back(engine.site().anchors[j].id, all[j]);
                      }
                      return out;
                    },
                    kQueryTimeout);
                AnchorAnswer a = service->AnchorsJson(calibration ? &*calibration : nullptr);
                SendJson(res, a.status, std::move(a.body));
              });
  rc.svr->Post("/api/v1/anchors/survey",
               [service](const httplib::Request& req, httplib::Response& res) {
                 AnchorAnswer a = service->Survey(req.body);
                 SendJson(res, a.status, std::move(a.body));
               });
}

}  // namespace rtls::server
