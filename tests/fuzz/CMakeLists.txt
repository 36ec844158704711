# Fuzz targets for every parser. Always built as corpus replays (ctest runs the committed corpus);
# with -DRTLS_FUZZ=ON and clang, also as libFuzzer programs:
#   cmake -S . -B build-fuzz -G Ninja -DCMAKE_CXX_COMPILER=clang++ -DRTLS_FUZZ=ON
#   build-fuzz/tests/fuzz/site_fuzzer -max_total_time=60 tests/fuzz/corpus/site
option(RTLS_FUZZ "Build the libFuzzer programs (needs clang)" OFF)

function(rtls_fuzz_target name lib)
  set(_corpus ${CMAKE_CURRENT_SOURCE_DIR}/corpus/${name})
  add_executable(${name}_fuzz_replay ${name}_fuzz.cc replay_main.cc)
  target_link_libraries(${name}_fuzz_replay PRIVATE ${lib} rtls_warnings)
  add_test(NAME fuzz_${name}_corpus COMMAND ${name}_fuzz_replay ${_corpus} ${ARGN})
  set_tests_properties(fuzz_${name}_corpus PROPERTIES LABELS fuzz)
  if(RTLS_FUZZ)
    add_executable(${name}_fuzzer ${name}_fuzz.cc)
    target_compile_options(${name}_fuzzer PRIVATE -fsanitize=fuzzer,address,undefined)
    target_link_options(${name}_fuzzer PRIVATE -fsanitize=fuzzer,address,undefined)
    target_link_libraries(${name}_fuzzer PRIVATE ${lib})
  endif()
endfunction()

rtls_fuzz_target(site rtls_core ${CMAKE_SOURCE_DIR}/tests/data/sites)
# The store's chunk, log record and stored fix text formats (db/track_chunk.h).
rtls_fuzz_target(chunk rtls_db)
# The --store URI check and its redaction (db/open_track_store.h).
rtls_fuzz_target(store_text rtls_db)
# The PostgreSQL store's chunk columns as it reads them back (db/pg_chunk.h).
rtls_fuzz_target(pg_chunk rtls_db)
# The --bus URI and subject tokens (bus/bus.h).
if(TARGET rtls_bus)
  rtls_fuzz_target(bus_uri rtls_bus)
endif()
if(TARGET rtls_server_lib)
  rtls_fuzz_target(report rtls_server_lib)
  # The bus messages between nodes (server/bus_node.h): report and fix messages.
  rtls_fuzz_target(bus_message rtls_server_lib)
  # Query parameters of track and export (server/query_params.h); checks its error JSON with nlohmann.
  rtls_fuzz_target(query rtls_server_lib)
  # The front door's request head checks (server/front_door.h).
  rtls_fuzz_target(front_door rtls_server_lib)
  target_link_libraries(query_fuzz_replay PRIVATE nlohmann_json::nlohmann_json)
  if(RTLS_FUZZ)
    target_link_libraries(query_fuzzer PRIVATE nlohmann_json::nlohmann_json)
  endif()
  # The omlox hub API decoders (server/omlox_wire.h); re-encodes what decodes.
  rtls_fuzz_target(omlox rtls_server_lib)
  target_link_libraries(omlox_fuzz_replay PRIVATE nlohmann_json::nlohmann_json)
  if(RTLS_FUZZ)
    target_link_libraries(omlox_fuzzer PRIVATE nlohmann_json::nlohmann_json)
  endif()
  # The omlox socket's protocol (server/omlox_socket.h): lines of client messages to one Socket.
  rtls_fuzz_target(omlox_socket rtls_server_lib)
  target_link_libraries(omlox_socket_fuzz_replay PRIVATE nlohmann_json::nlohmann_json)
  if(RTLS_FUZZ)
    target_link_libraries(omlox_socket_fuzzer PRIVATE nlohmann_json::nlohmann_json)
  endif()
endif()
