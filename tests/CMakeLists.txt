# One executable per *_test.cc, in a folder per layer that mirrors the source tree.
include(GoogleTest)

add_library(rtls_test_util INTERFACE)
# Tests are programs on top of everything: they see the whole tree (and tests/ for their helpers).
target_include_directories(rtls_test_util INTERFACE ${CMAKE_CURRENT_SOURCE_DIR} ${CMAKE_SOURCE_DIR})
target_compile_definitions(rtls_test_util INTERFACE
  RTLS_SHARED_DIR="${RTLS_SHARED_DIR}" RTLS_SOURCE_DIR="${CMAKE_SOURCE_DIR}")

# Labels: every gtest program's tests have its layer and "gtest"; those that run threads (ingest
# pipeline, servers, track writer) also "threads". tools/sanitize.sh builds rtls_test_programs (every
# gtest program and corpus replay, no server or tool) and runs -L '^(gtest|fuzz)$' under ASan+UBSan,
# and builds rtls_threaded_test_programs and runs -L '^threads$' under TSan.
set(RTLS_THREADED_TESTS server_pipeline_test server_server_test server_ws_server_test
    server_http_hardening_test db_track_writer_test db_track_writer_age_test
    db_sqlite_track_store_test db_crash_test)
add_custom_target(rtls_test_programs)
add_custom_target(rtls_threaded_test_programs)

function(rtls_add_tests layer lib)
  file(GLOB _tests CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/${layer}/*_test.cc)
  foreach(_src ${_tests})
    get_filename_component(_name ${_src} NAME_WE)
    set(_target ${layer}_${_name})
    add_executable(${_target} ${_src})
    target_link_libraries(${_target} PRIVATE ${lib} rtls_test_util rtls_warnings GTest::gtest_main
                          Threads::Threads)
    set(_labels ${layer} gtest)
    add_dependencies(rtls_test_programs ${_target})
    if(_target IN_LIST RTLS_THREADED_TESTS)
      list(APPEND _labels threads)
      add_dependencies(rtls_threaded_test_programs ${_target})
    endif()
    gtest_discover_tests(${_target} DISCOVERY_TIMEOUT 60)
    # More than one label: gtest_discover_tests's PROPERTIES would split the list, so a file that
    # ctest reads after the discovered tests sets them.
    set(_labels_file ${CMAKE_CURRENT_BINARY_DIR}/${_target}_labels.cmake)
    file(WRITE ${_labels_file} "if(NOT \"\${${_target}_TESTS}\" STREQUAL \"\")\n"
         "  set_tests_properties(\${${_target}_TESTS} PROPERTIES LABELS \"${_labels}\")\nendif()\n")
    set_property(DIRECTORY APPEND PROPERTY TEST_INCLUDE_FILES ${_labels_file})
  endforeach()
endfunction()

rtls_add_tests(core rtls_core)
if(TARGET rtls_sim)
  rtls_add_tests(sim rtls_sim)
endif()
if(TARGET rtls_db)
  rtls_add_tests(db rtls_db)
endif()
if(TARGET rtls_bus)
  rtls_add_tests(bus rtls_bus)
endif()
if(TARGET rtls_server_lib)
  rtls_add_tests(server rtls_server_lib)
endif()
if(TARGET rtls_eval)
  rtls_add_tests(tools rtls_eval)
endif()
if(TARGET tools_plan_test)
  target_link_libraries(tools_plan_test PRIVATE rtls_plan)
endif()
if(TARGET rtls-compare)
  add_test(NAME tools_compare_scipy
           COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/tools/compare_test.sh $<TARGET_FILE:rtls-compare>
                   ${CMAKE_SOURCE_DIR})
  set_tests_properties(tools_compare_scipy PROPERTIES SKIP_RETURN_CODE 77 LABELS tools TIMEOUT 300)
endif()
# The C++ sources as .clang-format says (tools/format.sh fixes them); skips without clang-format.
add_test(NAME repo_format COMMAND bash ${CMAKE_SOURCE_DIR}/tools/format.sh --check)
set_tests_properties(repo_format PROPERTIES SKIP_RETURN_CODE 77 LABELS tools TIMEOUT 600)
add_test(NAME repo_contract_copy COMMAND bash ${CMAKE_SOURCE_DIR}/tools/contract_check.sh)
set_tests_properties(repo_contract_copy PROPERTIES SKIP_RETURN_CODE 77 LABELS tools
                     ENVIRONMENT "RTLS_SHARED_DIR=${RTLS_SHARED_DIR}")
if(TARGET rtls-server)
  # Every curl example of README.md (its ```sh blocks) against the demo server.
  add_test(NAME server_readme_examples
           COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/server/readme_examples_test.sh
                   $<TARGET_FILE:rtls-server> ${CMAKE_SOURCE_DIR})
  set_tests_properties(server_readme_examples PROPERTIES SKIP_RETURN_CODE 77 LABELS server TIMEOUT 120)
endif()
if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/web/CMakeLists.txt)
  add_subdirectory(web)
endif()
add_subdirectory(fuzz)
# The corpus replays are test programs too.
get_property(_fuzz_targets DIRECTORY fuzz PROPERTY BUILDSYSTEM_TARGETS)
list(FILTER _fuzz_targets INCLUDE REGEX "_fuzz_replay$")
if(_fuzz_targets)
  add_dependencies(rtls_test_programs ${_fuzz_targets})
endif()

# The short soak (tools/soak.sh --short): a real rtls-server and rtls-load over HTTP and WebSocket;
# asserts nothing lost and no errors (503s are retried and allowed), never a time.
if(TARGET rtls-load AND TARGET rtls-server)
  foreach(_transport http ws)
    add_test(NAME load_soak_short_${_transport}
             COMMAND ${CMAKE_SOURCE_DIR}/tools/soak.sh ${CMAKE_BINARY_DIR} --short --transport ${_transport})
    set_tests_properties(load_soak_short_${_transport} PROPERTIES LABELS load TIMEOUT 180
                         RUN_SERIAL TRUE)  # a load test: alone, so that it slows no other test
  endforeach()
endif()

# tests/server/front_door_probe_test.cc probes the built rtls-server as a child process (issue #19): its
# peak RSS from /proc, /healthz during each probe; zlib builds the compressed body bombs.
if(TARGET server_front_door_probe_test AND TARGET rtls-server)
  find_package(ZLIB REQUIRED)
  target_compile_definitions(server_front_door_probe_test PRIVATE RTLS_SERVER_BINARY="$<TARGET_FILE:rtls-server>")
  target_link_libraries(server_front_door_probe_test PRIVATE ZLIB::ZLIB)
  add_dependencies(server_front_door_probe_test rtls-server)
endif()
# front_door_burst_test.cc: the login cookie, an ingest flood beside a live client, bodies counted
# before their DOM, track buffers after a burst, slow export readers; the same child process.
if(TARGET server_front_door_burst_test AND TARGET rtls-server)
  target_compile_definitions(server_front_door_burst_test PRIVATE RTLS_SERVER_BINARY="$<TARGET_FILE:rtls-server>")
  add_dependencies(server_front_door_burst_test rtls-server)
endif()

# tests/server/cluster_test.cc runs the built rtls-server as ingest, engine and api processes on a
# nats-server and a PostgreSQL the test starts, mqtt_ingest_test.cc one node with mosquitto_pub
# (each skips without them).
foreach(_t server_cluster_test server_cluster_failover_test server_mqtt_ingest_test)
  if(TARGET ${_t} AND TARGET rtls-server)
    target_compile_definitions(${_t} PRIVATE RTLS_SERVER_BINARY="$<TARGET_FILE:rtls-server>")
    add_dependencies(${_t} rtls-server)
  endif()
endforeach()

# tools/cluster/up.sh and down.sh (a 3-node NATS cluster, PostgreSQL, 2 engines, ingest, api on
# loopback): up, a few reports in and back out of the api node, down. Label "cluster"; skips (77)
# without nats-server, PostgreSQL, curl or python3.
if(TARGET rtls-server)
  add_test(NAME tools_cluster_up_down
           COMMAND ${CMAKE_SOURCE_DIR}/tools/cluster/cluster_up_test.sh $<TARGET_FILE:rtls-server>)
  set_tests_properties(tools_cluster_up_down PROPERTIES LABELS cluster SKIP_RETURN_CODE 77
                       TIMEOUT 240)
endif()

# tests/server/fault_test.cc runs the built rtls-server as a child process (kill -9 during ingest,
# disk full, a write lock held by another connection) and opens the file with SQLite afterwards.
if(TARGET server_fault_test AND TARGET rtls-server)
  find_package(SQLite3 REQUIRED)
  target_compile_definitions(server_fault_test PRIVATE RTLS_SERVER_BINARY="$<TARGET_FILE:rtls-server>")
  target_link_libraries(server_fault_test PRIVATE SQLite::SQLite3)
  add_dependencies(server_fault_test rtls-server)
  # An LD_PRELOAD shim that makes file writes fail with EROFS on demand (a read-only remount).
  add_library(rtls_fault_preload MODULE server/fault_preload.cc)
  target_link_libraries(rtls_fault_preload PRIVATE ${CMAKE_DL_LIBS})
  add_dependencies(server_fault_test rtls_fault_preload)
  target_compile_definitions(server_fault_test PRIVATE
                             RTLS_FAULT_PRELOAD="$<TARGET_FILE:rtls_fault_preload>")
endif()

# /metrics as Prometheus reads it (Debian's python3-prometheus-client): the real server with the
# simulator, parsed, no name clash, histograms well-formed and filled. Skips (77) without the module.
# Debian's python3 (/usr/bin), which has Debian's python3-* modules; not a python of PATH's.
if(TARGET rtls-server AND EXISTS /usr/bin/python3)
  add_test(NAME server_metrics_prometheus
           COMMAND /usr/bin/python3 ${CMAKE_CURRENT_SOURCE_DIR}/server/metrics_prometheus_test.py
                   $<TARGET_FILE:rtls-server> ${CMAKE_SOURCE_DIR})
  set_tests_properties(server_metrics_prometheus PROPERTIES LABELS server SKIP_RETURN_CODE 77
                       TIMEOUT 180)
endif()
