# Programs on top of the libraries: the papers' evaluation.
if(TARGET rtls_sim)
  add_library(rtls_eval STATIC eval/experiments.cc eval/real.cc)
  rtls_layer(rtls_eval core sim tools)
  target_link_libraries(rtls_eval PUBLIC rtls_core rtls_sim PRIVATE rtls_warnings)
  add_executable(rtls-eval eval/main.cc)
  target_link_libraries(rtls-eval PRIVATE rtls_eval rtls_warnings)
  target_compile_definitions(rtls-eval PRIVATE RTLS_CONFIG_DIR="${CMAKE_SOURCE_DIR}/config")
  # Our solver against scipy.optimize.least_squares on the same epochs (tools/compare/run.sh).
  add_executable(rtls-compare compare/compare.cc)
  target_link_libraries(rtls-compare PRIVATE rtls_core rtls_sim rtls_warnings)
endif()

# rtls-load: the end-to-end load tool (tools/load/): drives a running rtls-server over loopback.
if(TARGET rtls_server_lib)
  find_package(PkgConfig REQUIRED)
  pkg_check_modules(RTLS_LOAD_HTTPLIB REQUIRED IMPORTED_TARGET cpp-httplib)
  find_package(Boost REQUIRED)
  add_executable(rtls-load load/main.cc load/proc_stats.cc)
  rtls_layer(rtls-load core server tools)  # server/httplib_include.h
  target_link_libraries(rtls-load PRIVATE rtls_core nlohmann_json::nlohmann_json PkgConfig::RTLS_LOAD_HTTPLIB
                        Boost::headers Threads::Threads rtls_warnings)
  target_compile_definitions(rtls-load PRIVATE RTLS_CONFIG_DIR="${CMAKE_SOURCE_DIR}/config")
endif()
# The simulator through the Engine: link, rejection and per-zone accuracy figures of a site.
if(TARGET rtls_sim)
  add_executable(rtls-sim-accuracy sim_accuracy/main.cc)
  target_link_libraries(rtls-sim-accuracy PRIVATE rtls_core rtls_sim rtls_warnings)
  target_compile_definitions(rtls-sim-accuracy PRIVATE RTLS_CONFIG_DIR="${CMAKE_SOURCE_DIR}/config")
endif()
# The items scenario (issue 14): at-rest accuracy, shelf, level, moves (sim/item_scenario.h).
if(TARGET rtls_sim)
  add_executable(rtls-items items/main.cc)
  rtls_layer(rtls-items core sim tools)  # tools/cli_args.h
  target_link_libraries(rtls-items PRIVATE rtls_core rtls_sim rtls_warnings)
  target_compile_definitions(rtls-items PRIVATE RTLS_CONFIG_DIR="${CMAKE_SOURCE_DIR}/config")
endif()

# rtls-plan: the anchor planner (tools/plan/): candidate mounts, greedy Cramer-Rao placement.
add_library(rtls_plan STATIC plan/planner.cc)
rtls_layer(rtls_plan core tools)
target_link_libraries(rtls_plan PUBLIC rtls_core PRIVATE rtls_warnings)
add_executable(rtls-plan plan/main.cc)
target_link_libraries(rtls-plan PRIVATE rtls_plan rtls_warnings)
