# rtls_server_lib: codec, settings, pipeline, REST (cpp-httplib), WebSocket (Boost.Beast), Server.
# rtls-server: main.cc on top. httplib's and Beast's headers stay inside the .cc files (pimpl).
find_package(PkgConfig REQUIRED)
# Debian ships cpp-httplib compiled (libcpp-httplib.so), so CPPHTTPLIB_* macros have no effect on
# it: every tunable is set at run time instead (http_server.cc).
pkg_check_modules(HTTPLIB REQUIRED IMPORTED_TARGET cpp-httplib)
# Beast is header-only in Boost 1.74 (it needs Boost.System's headers only). No Beast/Asio config
# macros here: the tests' WebSocket client includes the same headers, and one program must see one
# configuration.
find_package(Boost REQUIRED)

set(RTLS_SERVER_SOURCES
  accuracy_routes.cc
  anchor_routes.cc
  api_doc_routes.cc
  auth.cc
  bus_node.cc
  codec.cc
  config_routes.cc
  export_routes.cc
  front_door.cc
  health_routes.cc
  http_connections.cc
  http_server.cc
  ingest.cc
  item_records.cc
  json_writer.cc
  login_routes.cc
  metrics.cc
  omlox_fences.cc
  omlox_hub.cc
  omlox_routes.cc
  omlox_socket.cc
  omlox_wire.cc
  pipeline.cc
  query_params.cc
  report_routes.cc
  routes.cc
  server.cc
  settings.cc
  site_routes.cc
  static_routes.cc
  tag_routes.cc
  wire.cc
  ws_server.cc
  zone_routes.cc
)
# docs/api/openapi.json built in (GET /api/v1/openapi.json); cmake re-runs when it changes.
file(READ ${CMAKE_SOURCE_DIR}/docs/api/openapi.json RTLS_OPENAPI_JSON)
set_property(DIRECTORY APPEND PROPERTY CMAKE_CONFIGURE_DEPENDS ${CMAKE_SOURCE_DIR}/docs/api/openapi.json)
configure_file(openapi_doc.cc.in ${CMAKE_CURRENT_BINARY_DIR}/openapi_doc.cc @ONLY)
add_library(rtls_server_lib STATIC ${RTLS_SERVER_SOURCES} ${CMAKE_CURRENT_BINARY_DIR}/openapi_doc.cc)
rtls_layer(rtls_server_lib core sim db bus server)
target_link_libraries(rtls_server_lib
  PUBLIC rtls_core rtls_db rtls_sim rtls_bus Threads::Threads
  PRIVATE nlohmann_json::nlohmann_json PkgConfig::HTTPLIB Boost::headers rtls_warnings)
# The web page's folder in the source tree: the default web_root when the settings name none and no
# web/ folder sits next to the binary.
target_compile_definitions(rtls_server_lib PRIVATE
  RTLS_WEB_ROOT="${CMAKE_SOURCE_DIR}/web" RTLS_VERSION="${PROJECT_VERSION}")

add_executable(rtls-server main.cc)
target_link_libraries(rtls-server PRIVATE rtls_server_lib rtls_warnings)
install(TARGETS rtls-server RUNTIME DESTINATION bin)
