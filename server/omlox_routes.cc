// The omlox hub API v2 REST surface under /v2 (OMLOX.md sections 2 and 7, M0): zones (read),
// providers, trackables and fences (CRUD), locations (read, and pushed by providers). Answers are
// written by server/omlox_wire.h; errors are omlox Error objects.
#include <string>
#include <utility>
#include <vector>

#include "db/wall_clock.h"
#include "server/omlox_hub.h"
#include "server/omlox_wire.h"
#include "server/routes.h"

namespace rtls::server {
namespace {

using omlox::Hub;

void SendOmloxError(httplib::Response& res, int status, std::string message) {
  SendJson(res, status, omlox::ErrorJson({status, std::move(message)}));
}

void NoContent(httplib::Response& res) { res.status = 204; }

// 204, or the push's refusal: 400 naming the field, 503 with Retry-After when the engine is busy
// (nothing was kept).
void SendPushResult(httplib::Response& res, Hub::PushResult result, const std::string& error) {
  if (result == Hub::PushResult::kOk) return NoContent(res);
  if (result == Hub::PushResult::kBusy) res.set_header("Retry-After", "1");
  SendOmloxError(res, result == Hub::PushResult::kBusy ? 503 : 400, error);
}

template <typename T, typename Write>
void SendArray(httplib::Response& res, const std::vector<T>& values, Write write) {
  SendJson(res, 200, omlox::ArrayJson(values, write));
}

void RegisterZones(httplib::Server& svr, Hub* hub) {
  svr.Get("/v2/zones", [hub](const httplib::Request&, httplib::Response& res) {
    SendJson(res, 200, omlox::IdsJson({hub->zone().id}));
  });
  svr.Get("/v2/zones/summary", [hub](const httplib::Request&, httplib::Response& res) {
    SendArray(res, std::vector<omlox::Zone>{hub->zone()}, omlox::WriteZone);
  });
  svr.Get(R"(/v2/zones/([^/]+))", [hub](const httplib::Request& req, httplib::Response& res) {
    if (req.matches[1] != hub->zone().id) return SendOmloxError(res, 404, "zone_id: no such zone");
    SendJson(res, 200, omlox::ObjectJson(hub->zone(), omlox::WriteZone));
  });
}

void RegisterProviders(httplib::Server& svr, Hub* hub) {
  svr.Get("/v2/providers", [hub](const httplib::Request&, httplib::Response& res) {
    std::vector<std::string> ids;
    for (const omlox::Provider& p : hub->Providers()) ids.push_back(p.id);
    SendJson(res, 200, omlox::IdsJson(ids));
  });
  svr.Get("/v2/providers/summary", [hub](const httplib::Request&, httplib::Response& res) {
    SendArray(res, hub->Providers(), omlox::WriteProvider);
  });
  svr.Post("/v2/providers", [hub](const httplib::Request& req, httplib::Response& res) {
    omlox::Provider p;
    std::string error;
    if (!omlox::ParseProvider(req.body, &p, &error)) return SendOmloxError(res, 400, error);
    if (!hub->CreateProvider(p))
      return SendOmloxError(res, 400, "id: provider \"" + p.id + "\" exists");
    res.set_header("Location", "/v2/providers/" + p.id);
    SendJson(res, 201, omlox::ObjectJson(p, omlox::WriteProvider));
  });
  svr.Delete("/v2/providers", [hub](const httplib::Request&, httplib::Response& res) {
    hub->DeleteCreatedProviders();
    NoContent(res);
  });

  // Locations of every provider (registered before /v2/providers/{id}).
  svr.Get("/v2/providers/locations", [hub](const httplib::Request&, httplib::Response& res) {
    SendArray(res, hub->Locations(), omlox::WriteLocation);
  });
  svr.Put("/v2/providers/locations", [hub](const httplib::Request& req, httplib::Response& res) {
    std::vector<omlox::Location> locations;
    std::string error;
    if (!omlox::ParseLocations(req.body, true, &locations, &error))
      return SendOmloxError(res, 400, error);
    SendPushResult(res, hub->Push(locations, db::WallClockNow(), &error), error);
  });
  svr.Delete("/v2/providers/locations", [hub](const httplib::Request&, httplib::Response& res) {
    hub->DeletePushedLocations();
    NoContent(res);
  });

  svr.Get(R"(/v2/providers/([^/]+))", [hub](const httplib::Request& req, httplib::Response& res) {
    const auto p = hub->FindProvider(req.matches[1]);
    if (!p) return SendOmloxError(res, 404, "provider_id: no such provider");
    SendJson(res, 200, omlox::ObjectJson(*p, omlox::WriteProvider));
  });
  svr.Put(R"(/v2/providers/([^/]+))", [hub](const httplib::Request& req, httplib::Response& res) {
    omlox::Provider p;
    std::string error;
    if (!omlox::ParseProvider(req.body, &p, &error)) return SendOmloxError(res, 400, error);
    if (p.id != req.matches[1])
      return SendOmloxError(res, 400, "id: differs from the path's provider_id");
    if (!hub->ReplaceProvider(p)) return SendOmloxError(res, 404, "provider_id: no such provider");
    NoContent(res);
  });
  svr.Delete(R"(/v2/providers/([^/]+))",
             [hub](const httplib::Request& req, httplib::Response& res) {
               if (!hub->DeleteProvider(req.matches[1])) {
                 return SendOmloxError(
                     res, 404, "provider_id: no provider created through the API with this id");
               }
               NoContent(res);
             });

  svr.Get(R"(/v2/providers/([^/]+)/location)",
          [hub](const httplib::Request& req, httplib::Response& res) {
            const auto l = hub->LocationOf(req.matches[1]);
            if (!l) return SendOmloxError(res, 404, "provider_id: no location of this provider");
            SendJson(res, 200, omlox::ObjectJson(*l, omlox::WriteLocation));
          });
  svr.Put(R"(/v2/providers/([^/]+)/location)",
          [hub](const httplib::Request& req, httplib::Response& res) {
            std::vector<omlox::Location> locations;
            std::string error;
            if (!omlox::ParseLocations(req.body, false, &locations, &error))
              return SendOmloxError(res, 400, error);
            if (locations.front().provider_id != req.matches[1]) {
              return SendOmloxError(res, 400, "provider_id: differs from the path's provider_id");
            }
            const omlox::Hub::PushResult pushed = hub->Push(locations, db::WallClockNow(), &error);
            if (error.rfind("[0].", 0) == 0) error.erase(0, 4);  // one Location, not an array
            SendPushResult(res, pushed, error);
          });
  svr.Delete(R"(/v2/providers/([^/]+)/location)",
             [hub](const httplib::Request& req, httplib::Response& res) {
               hub->DeletePushedLocation(req.matches[1]);
               NoContent(res);
             });
  svr.Get(R"(/v2/providers/([^/]+)/trackables)",
          [hub](const httplib::Request& req, httplib::Response& res) {
            const std::string id = req.matches[1];
            if (!hub->FindProvider(id))
              return SendOmloxError(res, 404, "provider_id: no such provider");
            std::vector<omlox::Trackable> out;
            for (const std::string& t : hub->TrackablesOf(id)) {
              if (auto found = hub->FindTrackable(t)) out.push_back(*found);
            }
            SendArray(res, out, omlox::WriteTrackable);
          });
  svr.Get(R"(/v2/providers/([^/]+)/fences)",
          [hub](const httplib::Request& req, httplib::Response& res) {
            const std::string id = req.matches[1];
            if (!hub->FindProvider(id))
              return SendOmloxError(res, 404, "provider_id: no such provider");
            std::vector<omlox::Fence> out;
            for (const omlox::Fence& f : hub->Fences()) {
              for (const std::string& p : hub->ProvidersIn(f)) {
                if (p == id) {
                  out.push_back(f);
                  break;
                }
              }
            }
            SendArray(res, out, omlox::WriteFence);
          });
}

void RegisterTrackables(httplib::Server& svr, Hub* hub) {
  svr.Get("/v2/trackables", [hub](const httplib::Request&, httplib::Response& res) {
    std::vector<std::string> ids;
    for (const omlox::Trackable& t : hub->Trackables()) ids.push_back(t.id);
    SendJson(res, 200, omlox::IdsJson(ids));
  });
  svr.Get("/v2/trackables/summary", [hub](const httplib::Request&, httplib::Response& res) {
    SendArray(res, hub->Trackables(), omlox::WriteTrackable);
  });
  svr.Post("/v2/trackables", [hub](const httplib::Request& req, httplib::Response& res) {
    omlox::Trackable t;
    std::string error;
    if (!omlox::ParseTrackable(req.body, &t, &error)) return SendOmloxError(res, 400, error);
    const auto created = hub->CreateTrackable(std::move(t));
    if (!created) return SendOmloxError(res, 400, "id: a trackable with this id exists");
    res.set_header("Location", "/v2/trackables/" + created->id);
    SendJson(res, 201, omlox::ObjectJson(*created, omlox::WriteTrackable));
  });
  svr.Delete("/v2/trackables", [hub](const httplib::Request&, httplib::Response& res) {
    hub->DeleteCreatedTrackables();
    NoContent(res);
  });
  svr.Get(R"(/v2/trackables/([^/]+))", [hub](const httplib::Request& req, httplib::Response& res) {
    const auto t = hub->FindTrackable(req.matches[1]);
    if (!t) return SendOmloxError(res, 404, "trackable_id: no such trackable");
    SendJson(res, 200, omlox::ObjectJson(*t, omlox::WriteTrackable));
  });
  svr.Put(R"(/v2/trackables/([^/]+))", [hub](const httplib::Request& req, httplib::Response& res) {
    omlox::Trackable t;
    std::string error;
    if (!omlox::ParseTrackable(req.body, &t, &error)) return SendOmloxError(res, 400, error);
    if (t.id.empty()) t.id = req.matches[1];
    if (t.id != req.matches[1])
      return SendOmloxError(res, 400, "id: differs from the path's trackable_id");
    if (!hub->ReplaceTrackable(t)) {
      return SendOmloxError(res, 404,
                            "trackable_id: no trackable created through the API with this id");
    }
    res.status = 200;  // omlox: 200 (not 204), with no body in the OpenAPI file
  });
  svr.Delete(R"(/v2/trackables/([^/]+))",
             [hub](const httplib::Request& req, httplib::Response& res) {
               if (!hub->DeleteTrackable(req.matches[1])) {
                 return SendOmloxError(
                     res, 404, "trackable_id: no trackable created through the API with this id");
               }
               NoContent(res);
             });
  // The most significant location: the newest of its providers' (no locating rules yet).
  svr.Get(R"(/v2/trackables/([^/]+)/location)",
          [hub](const httplib::Request& req, httplib::Response& res) {
            const auto t = hub->FindTrackable(req.matches[1]);
            if (!t) return SendOmloxError(res, 404, "trackable_id: no such trackable");
            std::optional<omlox::Location> best;
            for (const std::string& p : t->location_providers) {
              auto l = hub->LocationOf(p);
              if (l && (!best ||
                        l->timestamp_generated.value_or(0) > best->timestamp_generated.value_or(0)))
                best = l;
            }
            if (!best)
              return SendOmloxError(res, 404, "trackable_id: no location of this trackable yet");
            SendJson(res, 200, omlox::ObjectJson(*best, omlox::WriteLocation));
          });
  svr.Get(R"(/v2/trackables/([^/]+)/locations)",
          [hub](const httplib::Request& req, httplib::Response& res) {
            const auto t = hub->FindTrackable(req.matches[1]);
            if (!t) return SendOmloxError(res, 404, "trackable_id: no such trackable");
            std::vector<omlox::Location> out;
            for (const std::string& p : t->location_providers) {
              if (auto l = hub->LocationOf(p)) out.push_back(*l);
            }
            SendArray(res, out, omlox::WriteLocation);
          });
  svr.Get(R"(/v2/trackables/([^/]+)/providers)",
          [hub](const httplib::Request& req, httplib::Response& res) {
            const auto t = hub->FindTrackable(req.matches[1]);
            if (!t) return SendOmloxError(res, 404, "trackable_id: no such trackable");
            std::vector<omlox::Provider> out;
            for (const std::string& p : t->location_providers) {
              if (auto found = hub->FindProvider(p)) out.push_back(*found);
            }
            SendArray(res, out, omlox::WriteProvider);
          });
}

void RegisterFences(httplib::Server& svr, Hub* hub) {
  svr.Get("/v2/fences", [hub](const httplib::Request&, httplib::Response& res) {
    std::vector<std::string> ids;
    for (const omlox::Fence& f : hub->Fences()) ids.push_back(f.id);
    SendJson(res, 200, omlox::IdsJson(ids));
  });
  svr.Get("/v2/fences/summary", [hub](const httplib::Request&, httplib::Response& res) {
    SendArray(res, hub->Fences(), omlox::WriteFence);
  });
  svr.Post("/v2/fences", [hub](const httplib::Request& req, httplib::Response& res) {
    omlox::Fence f;
    std::string error;
    if (!omlox::ParseFence(req.body, &f, &error)) return SendOmloxError(res, 400, error);
    if (f.zone_id != hub->zone().id) return SendOmloxError(res, 400, "zone_id: no such zone");
    const auto created = hub->CreateFence(std::move(f));
    if (!created) return SendOmloxError(res, 400, "id: a fence with this id exists");
    res.set_header("Location", "/v2/fences/" + created->id);
    SendJson(res, 201, omlox::ObjectJson(*created, omlox::WriteFence));
  });
  svr.Delete("/v2/fences", [hub](const httplib::Request&, httplib::Response& res) {
    hub->DeleteCreatedFences();
    NoContent(res);
  });
  svr.Get(R"(/v2/fences/([^/]+))", [hub](const httplib::Request& req, httplib::Response& res) {
    const auto f = hub->FindFence(req.matches[1]);
    if (!f) return SendOmloxError(res, 404, "fence_id: no such fence");
    SendJson(res, 200, omlox::ObjectJson(*f, omlox::WriteFence));
  });
  svr.Put(R"(/v2/fences/([^/]+))", [hub](const httplib::Request& req, httplib::Response& res) {
    omlox::Fence f;
    std::string error;
    if (!omlox::ParseFence(req.body, &f, &error)) return SendOmloxError(res, 400, error);
    if (f.id.empty()) f.id = req.matches[1];
    if (f.id != req.matches[1])
      return SendOmloxError(res, 400, "id: differs from the path's fence_id");
    if (f.zone_id != hub->zone().id) return SendOmloxError(res, 400, "zone_id: no such zone");
    if (!hub->ReplaceFence(f)) {
      return SendOmloxError(res, 404, "fence_id: no fence created through the API with this id");
    }
    NoContent(res);
  });
  svr.Delete(R"(/v2/fences/([^/]+))", [hub](const httplib::Request& req, httplib::Response& res) {
    if (!hub->DeleteFence(req.matches[1])) {
      return SendOmloxError(res, 404, "fence_id: no fence created through the API with this id");
    }
    NoContent(res);
  });
  svr.Get(R"(/v2/fences/([^/]+)/providers)",
          [hub](const httplib::Request& req, httplib::Response& res) {
            const auto f = hub->FindFence(req.matches[1]);
            if (!f) return SendOmloxError(res, 404, "fence_id: no such fence");
            std::vector<omlox::Provider> out;
            for (const std::string& p : hub->ProvidersIn(*f)) {
              if (auto found = hub->FindProvider(p)) out.push_back(*found);
            }
            SendArray(res, out, omlox::WriteProvider);
          });
  svr.Get(R"(/v2/fences/([^/]+)/trackables)",
          [hub](const httplib::Request& req, httplib::Response& res) {
            const auto f = hub->FindFence(req.matches[1]);
            if (!f) return SendOmloxError(res, 404, "fence_id: no such fence");
            std::vector<omlox::Trackable> out;
            for (const std::string& p : hub->ProvidersIn(*f)) {
              for (const std::string& t : hub->TrackablesOf(p)) {
                if (auto found = hub->FindTrackable(t)) out.push_back(*found);
              }
            }
            SendArray(res, out, omlox::WriteTrackable);
          });
  svr.Get(R"(/v2/fences/([^/]+)/locations)",
          [hub](const httplib::Request& req, httplib::Response& res) {
            const auto f = hub->FindFence(req.matches[1]);
            if (!f) return SendOmloxError(res, 404, "fence_id: no such fence");
            std::vector<omlox::Location> out;
            for (const std::string& p : hub->ProvidersIn(*f)) {
              if (auto l = hub->LocationOf(p)) out.push_back(*l);
            }
            SendArray(res, out, omlox::WriteLocation);
          });
}

}  // namespace

void RegisterOmloxRoutes(const RouteContext& rc) {
  Hub* hub = rc.ctx->omlox;
  if (hub == nullptr) return;
  RegisterZones(*rc.svr, hub);
  RegisterProviders(*rc.svr, hub);
  RegisterTrackables(*rc.svr, hub);
  RegisterFences(*rc.svr, hub);
}

}  // namespace rtls::server
