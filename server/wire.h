// Every JSON shape of our wire contract (CONTRACT.md sections 2-6) in one place, over JsonWriter
// (server/json_writer.h); the omlox shapes are in server/omlox_wire.h. Handlers gather data and
// call one of these; none of them writes JSON itself. docs/api/openapi.json describes the same
// shapes, and the server tests check every answer against it.
//
// Adding a field to a shape: write it in the one function below that writes the shape, add it to
// docs/api/openapi.json (the tests fail on an answer the document does not allow), and to
// CONTRACT.md. A new shape: a Write*/…Json pair here.
#pragma once

#include <cstddef>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include "core/engine.h"
#include "core/fix.h"
#include "core/site.h"
#include "server/json_writer.h"

namespace rtls::server {

struct RejectedReport;
struct TagSummary;

// {"error": "...", "code": "..."} (CONTRACT.md section 5).
std::string ErrorJson(std::string_view message, std::string_view code);
// {"error", "code": "bad_parameter", "param"}: a query parameter the server refused.
std::string BadParameterJson(std::string_view message, std::string_view param);
// {"error", "code": "overloaded", "retry_after_s"}: an ingest body refused whole (503).
std::string OverloadedJson(std::string_view message, int retry_after_s);
// {"login": "cookie" | "open" | "none"}: POST /api/v1/login (a cookie set, or reads need no token)
// and /api/v1/logout ("none").
std::string LoginJson(std::string_view login);
// {"error": "db: ...", "code": "db_unhealthy", "db_code"}: /healthz when the store fails.
std::string DbUnhealthyJson(std::string_view message, int db_code);
// {"status": "ok", "db": "ok", "queue_depth"}: /healthz.
std::string HealthJson(std::size_t queue_depth);
// /healthz of a --bus node: HealthJson's fields with "status" "ok" or "degraded" and "node", the
// node's own JSON object (BusNode::HealthJson).
std::string NodeHealthJson(bool ok, std::size_t queue_depth, std::string_view node_json);

// {"accepted": N, "rejected": [{"index": I, "error": "..."}]}
std::string IngestReplyJson(std::size_t accepted, const std::vector<RejectedReport>& rejected);

// A JSON array of Fix objects (core's one Fix encoding).
std::string FixesJson(const std::vector<core::Fix>& fixes);

// The ZoneStats object of CONTRACT.md section 3.
void WriteZoneStats(JsonWriter& w, const core::ZoneStats& stats);
std::string ZoneStatsJson(const core::ZoneStats& stats);
// GET /api/v1/zones: [{"id","name","polygon":[[x,y],...],"stats"}], stats[i] for zones[i].
std::string ZonesJson(const std::vector<core::Zone>& zones,
                      const std::vector<core::ZoneStats>& stats);

// The `item` object of GET /api/v1/tags/{id}.
void WriteItem(JsonWriter& w, const core::ItemEstimate& item);
std::string ItemJson(const core::ItemEstimate& item);

// GET /api/v1/tags: [{"id","kind","last"}].
std::string TagsJson(const std::vector<TagSummary>& tags);
// GET /api/v1/tags/{id}: {"id","kind","last"} and, for an item tag, "item" (the estimate or null).
std::string TagJson(const TagSummary& tag, const std::optional<core::ItemEstimate>& item);

// GET /api/v1/tags/{id}/track: {"tag","points":[Fix...],"next": t or null}. `points(out)` appends
// the page's Fix texts separated by commas (the store's stored text: no re-encoding) and returns
// their count and where the next page starts.
struct TrackPoints {
  std::size_t count = 0;
  std::optional<double> next;
};
template <typename AppendPoints>
void AppendTrackJson(std::string_view tag, AppendPoints&& points, std::string* out) {
  JsonWriter w(out);
  std::optional<double> next;
  w.BeginObject().Key("tag").String(tag).Key("points").BeginArray();
  w.RawElements([&](std::string* o) {
    const TrackPoints page = points(o);
    next = page.next;
    return page.count;
  });
  w.EndArray().Key("next");
  if (next) {
    w.Number(*next);
  } else {
    w.Null();
  }
  w.EndObject();
}

// GET /api/v1/accuracy/grid: {"zone": id or null, "origin": [x, y], "step", "nx", "ny", "height",
// "model": "toa"|"tdoa", "max_range", "max_links", "line_of_sight", "cells", "covered",
// "mean_rmse", "mean_cep95", "rmse": [...], "cep95": [...]}, the cells row-major, null where there
// is no bound.
std::string AccuracyGridJson(const core::AccuracyGrid& grid, std::string_view zone,
                             const core::Site& site, const core::PredictionOptions& prediction);

// GET /api/v1/config.
// PUT /api/v1/site's answer: {"status": "applied", "persisted", "anchors": {"moved": [{"id",
// "moved"}], "added": [ids], "removed": [ids]}, "site": the site now running}. `moved`: anchors of
// both sites whose position changed, by how far (m).
std::string SiteChangeJson(const core::Site& before, const core::Site& after, bool persisted);
// {"error": "anchors[2].pos: ...", "code": "invalid_site", "field": "anchors[2].pos"}: a site that
// does not validate; `field` is the message's leading JSON path ("site" for the body as a whole).
std::string InvalidSiteJson(std::string_view message);

struct ConfigView {
  int http_port = 0;
  int ws_port = 0;
  std::string_view version;
  std::string_view solver_json;  // SolverOptionsJson (settings.h), already encoded
  std::string_view twr_formula;
  double twr_window_ms = 0.0;
  bool tracking = false;
  bool strict_tags = false;
  int flush_interval_ms = 0;
  bool auth_read = false;
  bool auth_ingest = false;
  std::size_t max_body_bytes = 0;
  std::size_t max_reports_per_body = 0;
  std::string_view site;
};
std::string ConfigJson(const ConfigView& config);

// /ws/live messages (CONTRACT.md section 4): {"type": "fixes"|"snapshot", "fixes": [...]},
// {"type": "zone", "tag", "zone", "event": "enter"|"exit", "t"}, {"type": "ping"}.
std::string LiveFixesMessage(std::string_view type, const std::vector<const core::Fix*>& fixes);
std::string LiveZoneMessage(const core::ZoneEvent& event);
// {"type": "proximity", "phase", "agv", "person", "t", "start_t", "distance", "agv_pos",
// "person_pos", "time_to_contact_s" (when approaching)}: docs/api-extensions.md.
std::string LiveProximityMessage(const core::ProximityEvent& event);
std::string LivePingMessage();

}  // namespace rtls::server
