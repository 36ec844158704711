// GET /api/v1/positions, /api/v1/tags, /api/v1/tags/{id} and /api/v1/tags/{id}/track
// (CONTRACT.md section 3).
#include <malloc.h>

#include <algorithm>
#include <memory>
#include <optional>
#include <string>
#include <utility>

#include "server/item_records.h"
#include "server/routes.h"
#include "server/wire.h"

namespace rtls::server {
namespace {

// A worker keeps its track buffer between requests up to this capacity; a larger answer's buffer
// leaves with the response and is freed once sent, and the freed memory is given back to the
// system (issue #19: 60 concurrent track requests left 393 MB held by the workers' buffers).
constexpr std::size_t kKeptTrackBuffer = 256 << 10;

constexpr const char* kBadTagId = "id: expected a tag id of 1-64 characters from [A-Za-z0-9._:-]";

// The item estimate of an item tag: the engine's, else the stored one (after a restart the engine
// has not re-estimated the item yet), else none.
std::optional<core::ItemEstimate> ItemOf(const HttpContext& ctx, const std::string& id) {
  std::optional<std::optional<core::ItemEstimate>> item =
      ctx.pipeline->Query<std::optional<core::ItemEstimate>>(
          [id](const core::Engine& engine) { return engine.Item(id); }, kQueryTimeout);
  if (item && *item) return **item;
  if (ctx.store != nullptr) {
    if (std::optional<db::ItemRecord> stored = ctx.store->Item(id)) return ItemEstimateOf(*stored);
  }
  return std::nullopt;
}

}  // namespace

void RegisterTagRoutes(const RouteContext& rc) {
  const HttpContext* ctx = rc.ctx;
  rc.svr->Get("/api/v1/positions", [ctx](const httplib::Request&, httplib::Response& res) {
    SendJson(res, 200, FixesJson(ctx->pipeline->LatestFixes()));
  });

  rc.svr->Get("/api/v1/tags", [ctx](const httplib::Request&, httplib::Response& res) {
    SendJson(res, 200, TagsJson(ctx->pipeline->Tags()));
  });

  rc.svr->Get(R"(/api/v1/tags/([^/]+))",
              [ctx](const httplib::Request& req, httplib::Response& res) {
                const std::string id = req.matches[1];
                if (!core::IsValidId(id)) return SendError(res, 400, kBadTagId, "bad_parameter");
                std::optional<TagSummary> tag = ctx->pipeline->Tag(id);
                if (!tag && ctx->store != nullptr) {
                  if (auto rec = ctx->store->Tag(id)) {
                    tag = TagSummary{
                        id, core::TagKindFromName(rec->kind).value_or(core::TagKind::kUnknown), {}};
                  }
                }
                if (!tag) return SendError(res, 404, "id: no tag \"" + id + "\"", "not_found");
                std::optional<core::ItemEstimate> item;
                if (tag->kind == core::TagKind::kItem) item = ItemOf(*ctx, id);
                SendJson(res, 200, TagJson(*tag, item));
              });

  rc.svr->Get(
      R"(/api/v1/tags/([^/]+)/track)", [ctx](const httplib::Request& req, httplib::Response& res) {
        const std::string id = req.matches[1];
        if (!core::IsValidId(id)) return SendError(res, 400, kBadTagId, "bad_parameter");
        TrackQuery query;
        QueryError bad;
        if (!ParseTrackQuery(Params(req), &query, &bad)) return SendJson(res, 400, bad.Json());
        if (ctx->store == nullptr) return SendError(res, 503, "store: no track store", "no_store");
        // Straight from the stored JSON text of each fix (TrackStore::AppendTrackPoints) into this
        // worker thread's reused buffer, sent from there: an hour of 10 Hz is ~10 MB, and a fresh
        // string per answer (plus httplib's copy into res.body) cost more in page faults than
        // building it. A large answer's buffer is not kept (kKeptTrackBuffer).
        thread_local std::string body;
        body.clear();
        db::TrackStore* store = ctx->store;
        AppendTrackJson(
            id,
            [&](std::string* out) {
              const db::TrackJsonPage page = store->AppendTrackPoints(
                  id, query.from, query.to, static_cast<int>(query.limit), out);
              return TrackPoints{page.points, page.next};
            },
            &body);
        std::shared_ptr<const std::string> big;
        if (body.capacity() > kKeptTrackBuffer) {
          big.reset(new std::string(std::move(body)), [](const std::string* s) {
            delete s;
            malloc_trim(0);  // glibc keeps freed heap pages otherwise (its mmap threshold adapts)
          });
          std::string().swap(body);
        }
        // The provider runs in this thread, before its next request; `big` lives as long as it.
        const std::string* data = big ? big.get() : &body;
        res.status = 200;
        res.set_content_provider(
            data->size(), "application/json",
            [data, big](std::size_t offset, std::size_t length, httplib::DataSink& sink) {
              const std::size_t n = std::min<std::size_t>(length, std::size_t{1} << 20);
              return sink.write(data->data() + offset, n);
            });
      });
}

}  // namespace rtls::server
