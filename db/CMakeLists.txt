# rtls_db: schema and migrations, the batched track writer, queries and export, over SQLite or
# PostgreSQL. SQLite and libpq stay PRIVATE: db/'s public headers only forward-declare their types.
find_package(SQLite3 REQUIRED)
# LZ4 compresses the stored chunks' texts (Debian liblz4-dev).
find_package(PkgConfig REQUIRED)
pkg_check_modules(LZ4 REQUIRED IMPORTED_TARGET liblz4)
# libpq (Debian libpq-dev) for the PostgreSQL store; PRIVATE like SQLite.
pkg_check_modules(LIBPQ REQUIRED IMPORTED_TARGET libpq)

add_library(rtls_db STATIC
  anchor_range_store.cc
  calibration_store.cc
  export.cc
  open_track_store.cc
  pg.cc
  pg_chunk.cc
  pg_track_store.cc
  schema.cc
  sqlite.cc
  sqlite_checkpointer.cc
  sqlite_chunks.cc
  sqlite_read_pool.cc
  sqlite_tails.cc
  sqlite_track_store.cc
  sqlite_write_path.cc
  track_chunk.cc
  track_json.cc
  track_writer.cc)
rtls_layer(rtls_db core db)
target_link_libraries(rtls_db
  PUBLIC rtls_core Threads::Threads
  PRIVATE SQLite::SQLite3 PkgConfig::LZ4 PkgConfig::LIBPQ rtls_warnings)
