# rtls_db: schema and migrations, the batched track writer, queries and export, over SQLite.
# SQLite stays PRIVATE: db/'s public headers only forward-declare its types.
find_package(SQLite3 REQUIRED)
# LZ4 compresses the stored chunks' texts (Debian liblz4-dev).
find_package(PkgConfig REQUIRED)
pkg_check_modules(LZ4 REQUIRED IMPORTED_TARGET liblz4)

add_library(rtls_db STATIC
  anchor_range_store.cc
  export.cc
  schema.cc
  sqlite.cc
  sqlite_track_store.cc
  track_chunk.cc
  track_json.cc
  track_writer.cc)
target_link_libraries(rtls_db
  PUBLIC rtls_core Threads::Threads
  PRIVATE SQLite::SQLite3 PkgConfig::LZ4 rtls_warnings)

# The storage benchmark is a plain program (it prints rows/s and ms; nothing asserts a time). It is
# defined here rather than in bench/, whose glob links only core and sim.
if(RTLS_BUILD_BENCH)
  # It talks HTTP to the real server (--server) with cpp-httplib's client.
  pkg_check_modules(DB_BENCH_HTTPLIB REQUIRED IMPORTED_TARGET cpp-httplib)
  add_executable(db_bench bench/db_bench.cc)
  target_link_libraries(db_bench PRIVATE rtls_db rtls_warnings PkgConfig::DB_BENCH_HTTPLIB)
endif()
