#include "db/open_track_store.h"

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
  if (!IsPostgres(uri)) return uri;
  // scheme://user:password@host...: the password is between the first ':' after the scheme and
  // the '@' that ends the user info.
  const std::size_t start = uri.find("://") + 3;
  const std::size_t at = uri.find('@', start);
  const std::size_t slash = uri.find('/', start);
  if (at == std::string::npos || (slash != std::string::npos && slash < at)) return uri;
  const std::size_t colon = uri.find(':', start);
  if (colon == std::string::npos || colon > at) return uri;
  return uri.substr(0, colon + 1) + "***" + uri.substr(at);
}

}  // namespace rtls::db
