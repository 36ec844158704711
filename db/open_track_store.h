// Opens the TrackStore a --store URI names (CONTRACT.md section 0):
//   sqlite:FILE              SqliteTrackStore on FILE (what --db FILE means)
//   postgresql://... , postgres://...   PgTrackStore (the URI goes to libpq as it is)
#pragma once

#include <memory>
#include <string>

#include "db/pg_track_store.h"
#include "db/sqlite_track_store.h"
#include "db/track_store.h"

namespace rtls::db {

struct StoreOptions {
  SqliteOptions sqlite;
  PgOptions pg;
};

// True when `uri` has one of the schemes above (and, for sqlite:, a file).
bool ValidStoreUri(const std::string& uri, std::string* why);
// Throws DbError when the URI is not one of the above or the store cannot be opened.
std::unique_ptr<TrackStore> OpenTrackStore(const std::string& uri,
                                           const StoreOptions& options = {});
// The URI with any password (user:PASSWORD@, ?password=) replaced by "***" (for logs and error
// messages); a sqlite: URI as it is.
std::string RedactStoreUri(const std::string& uri);

}  // namespace rtls::db
