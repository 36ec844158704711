#include "db/open_track_store.h"

#include <algorithm>

namespace rtls::db {
namespace {

bool StartsWith(const std::string& s, const char* prefix) { return s.rfind(prefix, 0) == 0; }

bool IsPostgres(const std::string& uri) {
  return StartsWith(uri, "postgresql://") || StartsWith(uri, "postgres://");
}

}  // namespace

bool ValidStoreUri(const std::string& uri, std::string* why) {
  if (StartsWith(uri, "sqlite:")) {
    if (uri.size() > 7) return true;
    *why = "sqlite: needs a file (sqlite:FILE)";
    return false;
  }
  if (IsPostgres(uri)) return true;
  *why = "'" + RedactStoreUri(uri) + "' is neither sqlite:FILE nor postgresql://...";
  return false;
}

std::unique_ptr<TrackStore> OpenTrackStore(const std::string& uri, const StoreOptions& options) {
  std::string why;
  if (!ValidStoreUri(uri, &why)) throw DbError(0, why);
  if (IsPostgres(uri)) return std::make_unique<PgTrackStore>(uri, options.pg);
  return std::make_unique<SqliteTrackStore>(uri.substr(7), options.sqlite);
}

std::string RedactStoreUri(const std::string& uri) {
  if (StartsWith(uri, "sqlite:")) return uri;
  // Any scheme (a mistyped one is echoed in ValidStoreUri's reason): scheme://user:password@host,
  // the password between the first ':' of the authority and its '@'; then ?...&password=...
  // values (libpq reads the password from either place).
  std::string out = uri;
  const std::size_t scheme = out.find("://");
  if (scheme == std::string::npos) return out;
  const std::size_t start = scheme + 3;
  const std::size_t end = std::min(out.find_first_of("/?#", start), out.size());
  const std::size_t at = out.find('@', start);
  const std::size_t colon = out.find(':', start);
  if (at < end && colon < at) out = out.substr(0, colon + 1) + "***" + out.substr(at);
  const std::size_t query = out.find('?', start);
  if (query == std::string::npos) return out;
  for (std::size_t p = out.find("password=", query); p != std::string::npos;
       p = out.find("password=", p + 1)) {
    if (out[p - 1] != '?' && out[p - 1] != '&') continue;
    const std::size_t value = p + 9;
    const std::size_t value_end = std::min(out.find('&', value), out.size());
    out.replace(value, value_end - value, "***");
  }
  return out;
}

}  // namespace rtls::db
