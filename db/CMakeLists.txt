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

# The storage benchmark is a plain program (it prints rows/s and ms; nothing asserts a time). It is
# defined here rather than in bench/, whose glob links only core and sim.
if(RTLS_BUILD_BENCH)
  # It talks HTTP to the real server (--server) with cpp-httplib's client.
  pkg_check_modules(DB_BENCH_HTTPLIB REQUIRED IMPORTED_TARGET cpp-httplib)
  add_executable(db_bench bench/db_bench.cc)
  # rtls_server_lib: the track answer's body is built as the server builds it (server/wire.h).
  target_link_libraries(db_bench PRIVATE rtls_db rtls_server_lib rtls_warnings PkgConfig::DB_BENCH_HTTPLIB)
endif()
