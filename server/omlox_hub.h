// The omlox hub's registry (OMLOX.md section 7, M0): the one Zone of the site floor, the
// providers (every tag of the site and every tag seen, type uwb, plus those created through the
// API), the trackables (AGVs, items and people of the site with stable UUIDs, plus created ones),
// the fences (our site zones, read-only, plus created ones) and the last pushed location of each
// provider that is not one of our tags. What the API creates is kept in a JSON file (the store's
// path + ".omlox.json") written whole on each change (write, then rename). Thread safe.
#pragma once

#include <map>
#include <mutex>
#include <optional>
#include <string>
#include <vector>

#include "core/fix.h"
#include "core/site.h"
#include "server/omlox_fences.h"
#include "server/omlox_model.h"
#include "server/pipeline.h"

namespace rtls::server::omlox {

class Hub {
 public:
  // `pipeline` must outlive the hub. `state_path` "": nothing persisted.
  Hub(const core::Site& site, Pipeline* pipeline, std::string state_path);

  // The site replaced (PUT /api/v1/site): the site zones' fences and the site's trackables follow
  // (their ids, like the Zone's, from the name the hub started with).
  void SetSite(const core::Site& site);

  // Reads the state file, if any; an error names the file and the field.
  core::Status Load();

  const Zone& zone() const { return zone_; }

  std::vector<Provider> Providers() const;
  std::optional<Provider> FindProvider(const std::string& id) const;
  // Create (false: it exists already) / replace (false: no such provider) / delete (false: none or
  // one of the site's tags, which cannot be removed).
  bool CreateProvider(const Provider& p);
  bool ReplaceProvider(const Provider& p);
  bool DeleteProvider(const std::string& id);
  void DeleteCreatedProviders();

  std::vector<Trackable> Trackables() const;
  std::optional<Trackable> FindTrackable(const std::string& id) const;
  // `t.id` "" gets a new UUID; the stored trackable is returned. nullopt: the id exists already.
  std::optional<Trackable> CreateTrackable(Trackable t);
  bool ReplaceTrackable(const Trackable& t);
  bool DeleteTrackable(const std::string& id);
  void DeleteCreatedTrackables();

  std::vector<Fence> Fences() const;
  std::optional<Fence> FindFence(const std::string& id) const;
  std::optional<Fence> CreateFence(Fence f);
  bool ReplaceFence(const Fence& f);
  bool DeleteFence(const std::string& id);  // false also for a site zone's fence
  void DeleteCreatedFences();
  // The fence of one of our site zones.
  std::optional<Fence> FenceOfZone(const std::string& zone_id) const;

  // Last location of a provider: our tag's latest fix, else the last pushed one.
  std::optional<Location> LocationOf(const std::string& provider_id) const;
  std::vector<Location> Locations() const;
  // Pushed locations (REST or the socket's location_updates): those in our frame (crs local,
  // source our Zone's id or foreign_id) enter the engine as core::PositionReport, all or none;
  // then every one is kept as its provider's last pushed location (the provider is created, with
  // its type, if it is new). Refused: kBadRequest naming the field ("[1].provider_id: ..."), or
  // kBusy when the pipeline refused the batch (503: nothing was kept).
  enum class PushResult { kOk, kBadRequest, kBusy };
  PushResult Push(const std::vector<Location>& locations, double now, std::string* error);
  void DeletePushedLocation(const std::string& provider_id);
  void DeletePushedLocations();

  // The Location of one of our fixes (source = the Zone, crs local, accuracy the horizontal
  // 1-sigma from the covariance, trackables filled in).
  Location LocationOfFix(const core::Fix& fix) const;
  // The same with the provider's trackables given (a batch reads them once).
  Location LocationOfFix(const core::Fix& fix, std::vector<std::string> trackables) const;
  // Trackables a provider belongs to (ids).
  std::vector<std::string> TrackablesOf(const std::string& provider_id) const;
  // Entry and exit of our fixes' tags in the fences created through the API, with their
  // tolerances and delays (server/omlox_fences.h), and the exits due by `now` (receive clock, s).
  // Called with every batch of fixes, and at least every few tens of ms without (the deadlines).
  std::vector<FenceEvent> TrackFences(const std::vector<core::Fix>& fixes, double now);
  // Providers inside a fence: for a site zone, the tags whose latest fix is in it; for a created
  // fence, those whose last location lies in its region.
  std::vector<std::string> ProvidersIn(const Fence& fence) const;

 private:
  void SaveLocked() const;
  std::vector<Location> LocationsLocked() const;
  bool IsSiteTag(const std::string& id) const;

  Pipeline* pipeline_;
  const std::string state_path_;
  Zone zone_;  // fixed at start

  mutable std::mutex mu_;
  core::Site site_;                            // replaced by SetSite, like the two below
  std::vector<Fence> zone_fences_;             // our site zones
  std::vector<Trackable> site_trackables_;     // AGVs, items, people of the site
  std::map<std::string, Provider> providers_;  // created or replaced through the API
  std::map<std::string, Trackable> trackables_;
  std::map<std::string, Fence> fences_;
  std::map<std::string, Location> pushed_;  // by provider id
  FenceTracker fence_tracker_;
};

}  // namespace rtls::server::omlox
