#include "server/wire.h"

#include <cmath>
#include <cstdio>

#include "server/codec.h"
#include "server/pipeline.h"

namespace rtls::server {
namespace {

void WriteErrorHead(JsonWriter& w, std::string_view message, std::string_view code) {
  w.Key("error").String(message).Key("code").String(code);
}

void WriteTagHead(JsonWriter& w, const TagSummary& tag) {
  w.Key("id").String(tag.id).Key("kind").String(core::TagKindName(tag.kind)).Key("last");
  if (tag.last) {
    w.Fix(*tag.last);
  } else {
    w.Null();
  }
}

void WriteCells(JsonWriter& w, const std::vector<double>& values) {
  w.BeginArray();
  for (double v : values) {
    if (v < 0.0) {
      w.Null();
    } else {
      // 0.1 mm is far below any bound drawn; it keeps the demo site's 16 000 cells (two arrays) at
      // 206 kB.
      w.Number(std::round(v * 1e4) / 1e4);
    }
  }
  w.EndArray();
}

}  // namespace

std::string ErrorJson(std::string_view message, std::string_view code) {
  std::string out;
  JsonWriter w(&out);
  w.BeginObject();
  WriteErrorHead(w, message, code);
  w.EndObject();
  return out;
}

std::string BadParameterJson(std::string_view message, std::string_view param) {
  std::string out;
  JsonWriter w(&out);
  w.BeginObject();
  WriteErrorHead(w, message, "bad_parameter");
  w.Key("param").String(param).EndObject();
  return out;
}

std::string OverloadedJson(std::string_view message, int retry_after_s) {
  std::string out;
  JsonWriter w(&out);
  w.BeginObject();
  WriteErrorHead(w, message, "overloaded");
  // The WebSocket reply has no header: the hint goes in the body too.
  w.Key("retry_after_s").Int(retry_after_s).EndObject();
  return out;
}

std::string LoginJson(std::string_view login) {
  std::string out;
  JsonWriter w(&out);
  w.BeginObject().Key("login").String(login).EndObject();
  return out;
}

std::string DbUnhealthyJson(std::string_view message, int db_code) {
  std::string out;
  JsonWriter w(&out);
  w.BeginObject();
  WriteErrorHead(w, message, "db_unhealthy");
  w.Key("db_code").Int(db_code).EndObject();
  return out;
}

std::string HealthJson(std::size_t queue_depth) {
  std::string out;
  JsonWriter w(&out);
  w.BeginObject().Key("status").String("ok").Key("db").String("ok");
  w.Key("queue_depth").Int(static_cast<std::int64_t>(queue_depth)).EndObject();
  return out;
}

std::string NodeHealthJson(bool ok, std::size_t queue_depth, std::string_view node_json) {
  std::string out;
  JsonWriter w(&out);
  w.BeginObject().Key("status").String(ok ? "ok" : "degraded").Key("db").String("ok");
  w.Key("queue_depth").Int(static_cast<std::int64_t>(queue_depth));
  w.Key("node").Raw(node_json).EndObject();
  return out;
}

std::string IngestReplyJson(std::size_t accepted, const std::vector<RejectedReport>& rejected) {
  std::string out;
  JsonWriter w(&out);
  w.BeginObject()
      .Key("accepted")
      .Int(static_cast<std::int64_t>(accepted))
      .Key("rejected")
      .BeginArray();
  for (const RejectedReport& r : rejected) {
    w.BeginObject()
        .Key("index")
        .Int(static_cast<std::int64_t>(r.index))
        .Key("error")
        .String(r.error);
    w.EndObject();
  }
  w.EndArray().EndObject();
  return out;
}

std::string FixesJson(const std::vector<core::Fix>& fixes) {
  std::string out;
  out.reserve(fixes.size() * 200 + 2);
  JsonWriter w(&out);
  w.BeginArray();
  for (const core::Fix& f : fixes) w.Fix(f);
  w.EndArray();
  return out;
}

void WriteZoneStats(JsonWriter& w, const core::ZoneStats& s) {
  w.BeginObject();
  w.Key("predicted").BeginObject();
  w.Key("rmse").Number(s.predicted_rmse).Key("cep95").Number(s.predicted_cep95);
  w.EndObject();
  w.Key("measured").BeginObject();
  w.Key("n").Int(static_cast<std::int64_t>(s.measured.n));
  w.Key("mean").Number(s.measured.mean).Key("rmse").Number(s.measured.rmse);
  w.Key("cep50").Number(s.measured.cep50).Key("cep95").Number(s.measured.cep95);
  w.Key("within").BeginObject();
  for (const auto& [radius, share] : s.measured.within) {
    // Keys as the contract writes them: "0.08", "0.15".
    char key[32];
    std::snprintf(key, sizeof(key), "%g", radius);
    w.Key(key).Number(share);
  }
  w.EndObject().EndObject();
  w.Key("live").BeginObject();
  w.Key("fixes_per_s").Number(s.fixes_per_s).Key("residual_rms").Number(s.residual_rms);
  w.Key("outlier_share").Number(s.outlier_share);
  w.EndObject().EndObject();
}

std::string ZoneStatsJson(const core::ZoneStats& stats) {
  std::string out;
  JsonWriter w(&out);
  WriteZoneStats(w, stats);
  return out;
}

std::string ZonesJson(const std::vector<core::Zone>& zones,
                      const std::vector<core::ZoneStats>& stats) {
  std::string out;
  JsonWriter w(&out);
  w.BeginArray();
  for (std::size_t i = 0; i < zones.size(); ++i) {
    const core::Zone& z = zones[i];
    w.BeginObject().Key("id").String(z.id).Key("name").String(z.name).Key("polygon").BeginArray();
    for (const core::Vec2& p : z.polygon) w.BeginArray().Number(p.x()).Number(p.y()).EndArray();
    w.EndArray().Key("stats");
    if (i < stats.size()) {
      WriteZoneStats(w, stats[i]);
    } else {
      w.Null();
    }
    w.EndObject();
  }
  w.EndArray();
  return out;
}

void WriteItem(JsonWriter& w, const core::ItemEstimate& item) {
  w.BeginObject().Key("pos").BeginArray();
  w.Number(item.pos.x()).Number(item.pos.y()).Number(item.pos.z()).EndArray();
  w.Key("sigma").Number(item.sigma).Key("since").Number(item.since);
  w.Key("shelf").StringOrNull(item.shelf).Key("zone").StringOrNull(item.zone);
  w.Key("state").String(item.state).Key("level");
  if (item.level) {
    w.Int(*item.level);
  } else {
    w.Null();
  }
  w.EndObject();
}

std::string ItemJson(const core::ItemEstimate& item) {
  std::string out;
  JsonWriter w(&out);
  WriteItem(w, item);
  return out;
}

std::string TagsJson(const std::vector<TagSummary>& tags) {
  std::string out;
  JsonWriter w(&out);
  w.BeginArray();
  for (const TagSummary& tag : tags) {
    w.BeginObject();
    WriteTagHead(w, tag);
    w.EndObject();
  }
  w.EndArray();
  return out;
}

std::string TagJson(const TagSummary& tag, const std::optional<core::ItemEstimate>& item) {
  std::string out;
  JsonWriter w(&out);
  w.BeginObject();
  WriteTagHead(w, tag);
  if (tag.kind == core::TagKind::kItem) {
    w.Key("item");
    if (item) {
      WriteItem(w, *item);
    } else {
      w.Null();
    }
  }
  w.EndObject();
  return out;
}

std::string AccuracyGridJson(const core::AccuracyGrid& grid, std::string_view zone,
                             const core::Site& site, const core::PredictionOptions& prediction) {
  std::string out;
  JsonWriter w(&out);
  w.BeginObject().Key("zone").StringOrNull(zone);
  w.Key("origin").BeginArray().Number(grid.origin.x()).Number(grid.origin.y()).EndArray();
  w.Key("step").Number(grid.step).Key("nx").Int(grid.nx).Key("ny").Int(grid.ny);
  w.Key("height").Number(site.tag_height);
  w.Key("model").String(site.radio.mode == core::RadioMode::kTdoa ? "tdoa" : "toa");
  w.Key("max_range").Number(prediction.max_range).Key("max_links").Int(prediction.max_links);
  w.Key("line_of_sight").Bool(prediction.line_of_sight);
  w.Key("cells").Int(grid.cells).Key("covered").Int(grid.covered);
  w.Key("mean_rmse").Number(grid.mean_rmse).Key("mean_cep95").Number(grid.mean_cep95);
  w.Key("rmse");
  WriteCells(w, grid.rmse);
  w.Key("cep95");
  WriteCells(w, grid.cep95);
  w.EndObject();
  return out;
}

std::string SiteChangeJson(const core::Site& before, const core::Site& after, bool persisted) {
  std::string out;
  JsonWriter w(&out);
  w.BeginObject().Key("status").String("applied").Key("persisted").Bool(persisted);
  w.Key("anchors").BeginObject().Key("moved").BeginArray();
  for (const core::Anchor& a : after.anchors) {
    const int old = before.AnchorIndex(a.id);
    if (old < 0) continue;
    const double moved = (a.pos - before.anchors[static_cast<std::size_t>(old)].pos).norm();
    if (moved > 0.0) w.BeginObject().Key("id").String(a.id).Key("moved").Number(moved).EndObject();
  }
  w.EndArray().Key("added").BeginArray();
  for (const core::Anchor& a : after.anchors) {
    if (before.AnchorIndex(a.id) < 0) w.String(a.id);
  }
  w.EndArray().Key("removed").BeginArray();
  for (const core::Anchor& a : before.anchors) {
    if (after.AnchorIndex(a.id) < 0) w.String(a.id);
  }
  w.EndArray().EndObject();
  w.Key("site").Raw(core::SiteToJson(after));
  w.EndObject();
  return out;
}

std::string InvalidSiteJson(std::string_view message) {
  const std::size_t colon = message.find(": ");
  const std::string_view field =
      colon == std::string_view::npos ? "site" : message.substr(0, colon);
  std::string out;
  JsonWriter w(&out);
  w.BeginObject().Key("error").String(message).Key("code").String("invalid_site");
  w.Key("field").String(field).EndObject();
  return out;
}

std::string ConfigJson(const ConfigView& c) {
  std::string out;
  JsonWriter w(&out);
  w.BeginObject();
  w.Key("http_port").Int(c.http_port).Key("ws_port").Int(c.ws_port);
  w.Key("version").String(c.version).Key("solver").Raw(c.solver_json);
  w.Key("twr_formula").String(c.twr_formula).Key("twr_window_ms").Number(c.twr_window_ms);
  w.Key("tracking").Bool(c.tracking).Key("strict_tags").Bool(c.strict_tags);
  w.Key("flush_interval_ms").Int(c.flush_interval_ms);
  w.Key("ws_paths").BeginObject().Key("live").String("/ws/live").Key("ingest").String("/ws/ingest");
  w.EndObject();
  w.Key("auth").BeginObject().Key("read").Bool(c.auth_read).Key("ingest").Bool(c.auth_ingest);
  w.EndObject();
  w.Key("limits").BeginObject();
  w.Key("max_body_bytes").Int(static_cast<std::int64_t>(c.max_body_bytes));
  w.Key("max_reports_per_body").Int(static_cast<std::int64_t>(c.max_reports_per_body));
  w.EndObject();
  w.Key("site").String(c.site).EndObject();
  return out;
}

std::string LiveFixesMessage(std::string_view type, const std::vector<const core::Fix*>& fixes) {
  std::string out;
  out.reserve(32 + 300 * fixes.size());  // ~270 B a fix: one allocation for a 100 ms batch
  JsonWriter w(&out);
  w.BeginObject().Key("type").String(type).Key("fixes").BeginArray();
  for (const core::Fix* f : fixes) w.Fix(*f);
  w.EndArray().EndObject();
  return out;
}

std::string LiveZoneMessage(const core::ZoneEvent& e) {
  std::string out;
  JsonWriter w(&out);
  w.BeginObject().Key("type").String("zone").Key("tag").String(e.tag).Key("zone").String(e.zone);
  w.Key("event").String(e.enter ? "enter" : "exit").Key("t").Number(e.t).EndObject();
  return out;
}

std::string LiveProximityMessage(const core::ProximityEvent& e) {
  std::string out;
  JsonWriter w(&out);
  w.BeginObject().Key("type").String("proximity");
  w.Key("phase").String(core::ProximityPhaseName(e.phase));
  w.Key("agv").String(e.agv).Key("person").String(e.person);
  w.Key("t").Number(e.t).Key("start_t").Number(e.start_time).Key("distance").Number(e.distance);
  w.Key("agv_pos").BeginArray().Number(e.agv_pos.x()).Number(e.agv_pos.y()).EndArray();
  w.Key("person_pos").BeginArray().Number(e.person_pos.x()).Number(e.person_pos.y()).EndArray();
  if (e.time_to_contact) w.Key("time_to_contact_s").Number(*e.time_to_contact);
  w.EndObject();
  return out;
}

std::string LivePingMessage() {
  std::string out;
  JsonWriter(&out).BeginObject().Key("type").String("ping").EndObject();
  return out;
}

}  // namespace rtls::server
