// The SQLite schema and its migrations (internal to db/). Version 1 is the first layout; each later
// version is one step applied in its own transaction, recorded in schema_version. Opening a file
// applies the missing steps; a file newer than this build is refused.
#pragma once

#include "db/sqlite.h"

namespace rtls::db::schema {

inline constexpr int kCurrentVersion = 5;

// 0 for a file without the schema_version table (new or not ours).
int ReadVersion(sqlite::Connection& conn);
// Applies the steps up to `target` (<= kCurrentVersion). Throws DbError when the file is newer
// than `target`, or when steps are due on a read-only connection.
void MigrateTo(sqlite::Connection& conn, int target);

}  // namespace rtls::db::schema
