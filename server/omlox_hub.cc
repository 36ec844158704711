#include "server/omlox_hub.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <nlohmann/json.hpp>
#include <set>
#include <sstream>

#include "core/site_geometry.h"
#include "server/omlox_wire.h"

namespace rtls::server::omlox {
namespace {

using nlohmann::json;

bool IsTrackableKind(core::TagKind kind) {
  return kind == core::TagKind::kAgv || kind == core::TagKind::kItem ||
         kind == core::TagKind::kPerson;
}

}  // namespace

Hub::Hub(const core::Site& site, Pipeline* pipeline, std::string state_path)
    : pipeline_(pipeline), state_path_(std::move(state_path)) {
  zone_.id = NameUuid("rtls-zone:" + site.name);
  zone_.foreign_id = site.name;
  zone_.name = site.name;
  SetSite(site);
}

void Hub::SetSite(const core::Site& site) {
  // Ids from the name the hub started with: a renamed site keeps its omlox Zone and fences.
  const std::string& name = zone_.foreign_id;
  std::vector<Fence> zone_fences;
  std::vector<Trackable> site_trackables;
  for (const core::Zone& z : site.zones) {
    Fence f;
    f.id = NameUuid("rtls-fence:" + name + "/" + z.id);
    f.polygon = Polygon{z.polygon};
    f.crs = "local";
    f.zone_id = zone_.id;
    f.foreign_id = z.id;
    f.name = z.name;
    // Our zone events: entry on the first fix inside, exit on the first fix outside (no tolerance,
    // no delay, no timeout).
    f.timeout = -1;
    f.exit_tolerance = 0.0;
    f.tolerance_timeout = 0;
    f.exit_delay = 0;
    zone_fences.push_back(std::move(f));
  }
  for (const core::TagInfo& tag : site.tags) {
    if (!IsTrackableKind(tag.kind)) continue;
    Trackable t;
    t.id = NameUuid("rtls-trackable:" + name + "/" + tag.id);
    t.type = "omlox";
    t.name = tag.id;
    t.location_providers = {tag.id};
    t.properties = json{{"kind", core::TagKindName(tag.kind)}}.dump();
    site_trackables.push_back(std::move(t));
  }
  std::lock_guard<std::mutex> lock(mu_);
  site_ = site;
  zone_fences_ = std::move(zone_fences);
  site_trackables_ = std::move(site_trackables);
}

core::Status Hub::Load() {
  if (state_path_.empty()) return core::Status::Ok();
  std::ifstream in(state_path_);
  if (!in) return core::Status::Ok();  // nothing created yet
  std::stringstream text;
  text << in.rdbuf();
  const json doc = json::parse(text.str(), nullptr, false);
  if (doc.is_discarded() || !doc.is_object()) {
    return core::Status::Error(state_path_ + ": not a JSON object");
  }
  std::lock_guard<std::mutex> lock(mu_);
  std::string error;
  for (const char* key : {"providers", "trackables", "fences"}) {
    auto it = doc.find(key);
    if (it == doc.end()) continue;
    if (!it->is_array())
      return core::Status::Error(state_path_ + ": " + key + ": expected an array");
    for (std::size_t i = 0; i < it->size(); ++i) {
      const std::string item = (*it)[i].dump();
      const std::string at = state_path_ + ": " + key + "[" + std::to_string(i) + "].";
      if (std::string_view(key) == "providers") {
        Provider p;
        if (!ParseProvider(item, &p, &error)) return core::Status::Error(at + error);
        providers_[p.id] = p;
      } else if (std::string_view(key) == "trackables") {
        Trackable t;
        if (!ParseTrackable(item, &t, &error) || t.id.empty())
          return core::Status::Error(at + error);
        trackables_[t.id] = t;
      } else {
        Fence f;
        if (!ParseFence(item, &f, &error) || f.id.empty()) return core::Status::Error(at + error);
        fences_[f.id] = f;
      }
    }
  }
  return core::Status::Ok();
}

void Hub::SaveLocked() const {
  if (state_path_.empty()) return;
  std::string out;
  JsonWriter w(&out);
  w.BeginObject().Key("providers").BeginArray();
  for (const auto& [id, p] : providers_) WriteProvider(w, p);
  w.EndArray().Key("trackables").BeginArray();
  for (const auto& [id, t] : trackables_) WriteTrackable(w, t);
  w.EndArray().Key("fences").BeginArray();
  for (const auto& [id, f] : fences_) WriteFence(w, f);
  w.EndArray().EndObject();
  const std::string tmp = state_path_ + ".tmp";
  {
    std::ofstream file(tmp, std::ios::trunc);
    file << out << '\n';
    if (!file) {
      std::fprintf(stderr, "rtls-server: omlox: cannot write %s\n", tmp.c_str());
      return;
    }
  }
  if (std::rename(tmp.c_str(), state_path_.c_str()) != 0) {
    std::fprintf(stderr, "rtls-server: omlox: cannot replace %s\n", state_path_.c_str());
  }
}

bool Hub::IsSiteTag(const std::string& id) const { return site_.FindTag(id) != nullptr; }

std::vector<Provider> Hub::Providers() const {
  std::map<std::string, Provider> all;
  for (const TagSummary& tag : pipeline_->Tags()) {
    Provider p;
    p.id = tag.id;
    p.type = "uwb";
    p.name = tag.id;
    all[p.id] = p;
  }
  std::lock_guard<std::mutex> lock(mu_);
  for (const auto& [id, p] : providers_) all[id] = p;
  std::vector<Provider> out;
  for (auto& [id, p] : all) out.push_back(std::move(p));
  return out;
}

std::optional<Provider> Hub::FindProvider(const std::string& id) const {
  {
    std::lock_guard<std::mutex> lock(mu_);
    auto it = providers_.find(id);
    if (it != providers_.end()) return it->second;
  }
  if (pipeline_->Tag(id)) {
    Provider p;
    p.id = id;
    p.type = "uwb";
    p.name = id;
    return p;
  }
  return std::nullopt;
}

bool Hub::CreateProvider(const Provider& p) {
  if (FindProvider(p.id)) return false;
  std::lock_guard<std::mutex> lock(mu_);
  providers_[p.id] = p;
  SaveLocked();
  return true;
}

bool Hub::ReplaceProvider(const Provider& p) {
  if (!FindProvider(p.id)) return false;
  std::lock_guard<std::mutex> lock(mu_);
  providers_[p.id] = p;
  SaveLocked();
  return true;
}

bool Hub::DeleteProvider(const std::string& id) {
  std::lock_guard<std::mutex> lock(mu_);
  if (providers_.erase(id) == 0) return false;
  pushed_.erase(id);
  SaveLocked();
  return true;
}

void Hub::DeleteCreatedProviders() {
  std::lock_guard<std::mutex> lock(mu_);
  providers_.clear();
  pushed_.clear();
  SaveLocked();
}

std::vector<Trackable> Hub::Trackables() const {
  std::lock_guard<std::mutex> lock(mu_);
  std::vector<Trackable> out = site_trackables_;
  for (const auto& [id, t] : trackables_) out.push_back(t);
  return out;
}

std::optional<Trackable> Hub::FindTrackable(const std::string& id) const {
  std::lock_guard<std::mutex> lock(mu_);
  for (const Trackable& t : site_trackables_) {
    if (t.id == id) return t;
  }
  auto it = trackables_.find(id);
  if (it == trackables_.end()) return std::nullopt;
  return it->second;
}

std::optional<Trackable> Hub::CreateTrackable(Trackable t) {
  if (t.id.empty()) t.id = NewUuid();
  if (FindTrackable(t.id)) return std::nullopt;
  std::lock_guard<std::mutex> lock(mu_);
  trackables_[t.id] = t;
  SaveLocked();
  return t;
}

bool Hub::ReplaceTrackable(const Trackable& t) {
  std::lock_guard<std::mutex> lock(mu_);
  auto it = trackables_.find(t.id);
  if (it == trackables_.end()) return false;
  it->second = t;
  SaveLocked();
  return true;
}

bool Hub::DeleteTrackable(const std::string& id) {
  std::lock_guard<std::mutex> lock(mu_);
  if (trackables_.erase(id) == 0) return false;
  SaveLocked();
  return true;
}

void Hub::DeleteCreatedTrackables() {
  std::lock_guard<std::mutex> lock(mu_);
  trackables_.clear();
  SaveLocked();
}

std::vector<Fence> Hub::Fences() const {
  std::lock_guard<std::mutex> lock(mu_);
  std::vector<Fence> out = zone_fences_;
  for (const auto& [id, f] : fences_) out.push_back(f);
  return out;
}

std::optional<Fence> Hub::FindFence(const std::string& id) const {
  std::lock_guard<std::mutex> lock(mu_);
  for (const Fence& f : zone_fences_) {
    if (f.id == id) return f;
  }
  auto it = fences_.find(id);
  if (it == fences_.end()) return std::nullopt;
  return it->second;
}

std::optional<Fence> Hub::FenceOfZone(const std::string& zone_id) const {
  std::lock_guard<std::mutex> lock(mu_);
  for (const Fence& f : zone_fences_) {
    if (f.foreign_id == zone_id) return f;
  }
  return std::nullopt;
}

std::optional<Fence> Hub::CreateFence(Fence f) {
  if (f.id.empty()) f.id = NewUuid();
  if (FindFence(f.id)) return std::nullopt;
  std::lock_guard<std::mutex> lock(mu_);
  fences_[f.id] = f;
  SaveLocked();
  return f;
}

bool Hub::ReplaceFence(const Fence& f) {
  std::lock_guard<std::mutex> lock(mu_);
  auto it = fences_.find(f.id);
  if (it == fences_.end()) return false;
  it->second = f;
  SaveLocked();
  return true;
}

bool Hub::DeleteFence(const std::string& id) {
  std::lock_guard<std::mutex> lock(mu_);
  if (fences_.erase(id) == 0) return false;
  SaveLocked();
  return true;
}

void Hub::DeleteCreatedFences() {
  std::lock_guard<std::mutex> lock(mu_);
  fences_.clear();
  SaveLocked();
}

std::vector<std::string> Hub::TrackablesOf(const std::string& provider_id) const {
  std::vector<std::string> out;
  for (const Trackable& t : Trackables()) {
    for (const std::string& p : t.location_providers) {
      if (p == provider_id) {
        out.push_back(t.id);
        break;
      }
    }
  }
  return out;
}

Location Hub::LocationOfFix(const core::Fix& fix) const {
  return LocationOfFix(fix, TrackablesOf(fix.tag));
}

Location Hub::LocationOfFix(const core::Fix& fix, std::vector<std::string> trackables) const {
  Location l;
  l.position = fix.pos;
  l.source = zone_.id;
  l.provider_type = "uwb";
  if (fix.source == core::FixSource::kPosition) {
    // A pushed position: its provider's own type.
    std::lock_guard<std::mutex> lock(mu_);
    auto it = providers_.find(fix.tag);
    if (it != providers_.end()) l.provider_type = it->second.type;
  }
  l.provider_id = fix.tag;
  l.trackables = std::move(trackables);
  l.timestamp_generated = fix.t;
  l.crs = "local";
  const double var = 0.5 * (fix.cov(0, 0) + fix.cov(1, 1));
  if (std::isfinite(var) && var > 0.0) l.accuracy = std::sqrt(var);
  l.floor = zone_.floor;
  return l;
}

std::optional<Location> Hub::LocationOf(const std::string& provider_id) const {
  std::optional<core::Fix> fix = pipeline_->LatestFix(provider_id);
  {
    // The pushed location as it was given (its properties, source, accuracy) unless a newer fix.
    std::lock_guard<std::mutex> lock(mu_);
    auto it = pushed_.find(provider_id);
    if (it != pushed_.end() && (!fix || it->second.timestamp_generated.value_or(0.0) >= fix->t)) {
      return it->second;
    }
  }
  if (fix) return LocationOfFix(*fix);
  return std::nullopt;
}

std::vector<Location> Hub::Locations() const {
  std::vector<Location> out;
  std::set<std::string> ours;
  for (const core::Fix& fix : pipeline_->LatestFixes()) {
    out.push_back(LocationOfFix(fix));
    ours.insert(fix.tag);
  }
  std::lock_guard<std::mutex> lock(mu_);
  for (const auto& [id, l] : pushed_) {
    if (ours.count(id) == 0) out.push_back(l);
  }
  return out;
}

Hub::PushResult Hub::Push(const std::vector<Location>& locations, double now, std::string* error) {
  std::vector<Location> with_trackables;
  std::vector<core::Measurement> reports;
  for (std::size_t i = 0; i < locations.size(); ++i) {
    Location l = locations[i];
    if (!core::IsValidId(l.provider_id)) {
      *error = "[" + std::to_string(i) + "].provider_id: not a valid id (letters, digits, - _ . :)";
      return PushResult::kBadRequest;
    }
    l.trackables = TrackablesOf(l.provider_id);
    if (!l.timestamp_generated) l.timestamp_generated = now;
    if (l.crs == "local" && (l.source == zone_.id || l.source == zone_.foreign_id)) {
      core::PositionReport p;
      p.tag = l.provider_id;
      p.t = *l.timestamp_generated;
      p.x = l.position.x();
      p.y = l.position.y();
      p.z = l.position.z();
      p.accuracy = l.accuracy;
      reports.emplace_back(std::move(p));
    }
    with_trackables.push_back(std::move(l));
  }
  if (!reports.empty() && pipeline_->Submit(std::move(reports), now) != SubmitResult::kQueued) {
    *error = "locations: the engine is busy, retry";
    return PushResult::kBusy;
  }
  std::lock_guard<std::mutex> lock(mu_);
  bool created = false;
  for (Location& l : with_trackables) {
    if (providers_.count(l.provider_id) == 0 && !IsSiteTag(l.provider_id)) {
      Provider p;
      p.id = l.provider_id;
      p.type = l.provider_type;
      providers_[p.id] = p;
      created = true;
    }
    pushed_[l.provider_id] = std::move(l);
  }
  if (created) SaveLocked();
  return PushResult::kOk;
}

void Hub::DeletePushedLocation(const std::string& provider_id) {
  std::lock_guard<std::mutex> lock(mu_);
  pushed_.erase(provider_id);
}

void Hub::DeletePushedLocations() {
  std::lock_guard<std::mutex> lock(mu_);
  pushed_.clear();
}

std::vector<FenceEvent> Hub::TrackFences(const std::vector<core::Fix>& fixes, double now) {
  std::vector<FenceEvent> out;
  std::lock_guard<std::mutex> lock(mu_);
  if (fences_.empty()) {
    if (fence_tracker_.inside() > 0) fence_tracker_.Keep({});
    return out;
  }
  std::vector<std::string> ids;
  for (const auto& [id, f] : fences_) ids.push_back(id);
  fence_tracker_.Keep(ids);
  for (const core::Fix& fix : fixes) {
    auto p = providers_.find(fix.tag);
    const Provider* provider = p == providers_.end() ? nullptr : &p->second;
    const Trackable* trackable = nullptr;
    std::vector<std::string> trackables;
    auto note = [&](const Trackable& t) {
      if (std::find(t.location_providers.begin(), t.location_providers.end(), fix.tag) ==
          t.location_providers.end()) {
        return;
      }
      if (trackable == nullptr) trackable = &t;
      trackables.push_back(t.id);
    };
    for (const Trackable& t : site_trackables_) note(t);
    for (const auto& [id, t] : trackables_) note(t);
    for (const auto& [id, f] : fences_) {
      if (f.crs != "local") continue;  // no projection yet
      fence_tracker_.Update(f, ResolveRules(f, trackable, provider), fix.tag, trackables,
                            fix.pos.head<2>(), fix.t, now, &out);
    }
  }
  fence_tracker_.Expire(now, &out);
  return out;
}

std::vector<std::string> Hub::ProvidersIn(const Fence& fence) const {
  std::vector<std::string> out;
  const bool site_zone =
      FenceOfZone(fence.foreign_id).has_value() && fence.id == FenceOfZone(fence.foreign_id)->id;
  if (site_zone) {
    for (const core::Fix& fix : pipeline_->LatestFixes()) {
      if (fix.zone == fence.foreign_id) out.push_back(fix.tag);
    }
    return out;
  }
  for (const Location& l : Locations()) {
    const core::Vec2 p(l.position.x(), l.position.y());
    bool inside = false;
    if (fence.polygon) {
      inside = core::PointInPolygon(fence.polygon->ring, p);
    } else if (fence.point && fence.radius) {
      inside = (p - *fence.point).norm() <= *fence.radius;
    }
    if (inside) out.push_back(l.provider_id);
  }
  return out;
}

}  // namespace rtls::server::omlox
