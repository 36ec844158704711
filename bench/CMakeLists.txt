# One Google Benchmark program per *_bench.cc; they print figures, nothing asserts a time.
file(GLOB _benches CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*_bench.cc)
foreach(_src ${_benches})
  get_filename_component(_name ${_src} NAME_WE)
  add_executable(${_name} ${_src})
  target_link_libraries(${_name} PRIVATE rtls_core rtls_warnings benchmark::benchmark)
  if(TARGET rtls_sim)
    target_link_libraries(${_name} PRIVATE rtls_sim)
  endif()
endforeach()
# The ingest path end to end needs the server library (codec, pipeline, hub) and db/.
if(TARGET ingest_bench AND TARGET rtls_server_lib)
  target_link_libraries(ingest_bench PRIVATE rtls_server_lib)
endif()
# The storage benchmark (db_bench) is a plain program (it prints rows/s and ms; nothing asserts a
# time) that also talks HTTP to the real server (--server) with cpp-httplib's client and builds the
# track answer's body as the server does (server/wire.h).
if(TARGET db_bench AND TARGET rtls_server_lib)
  find_package(PkgConfig REQUIRED)
  pkg_check_modules(DB_BENCH_HTTPLIB REQUIRED IMPORTED_TARGET cpp-httplib)
  target_link_libraries(db_bench PRIVATE rtls_db rtls_server_lib PkgConfig::DB_BENCH_HTTPLIB)
elseif(TARGET db_bench)
  set_target_properties(db_bench PROPERTIES EXCLUDE_FROM_ALL ON)
endif()
