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

file(GLOB RTLS_SERVER_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cc)
list(REMOVE_ITEM RTLS_SERVER_SOURCES ${CMAKE_CURRENT_SOURCE_DIR}/main.cc)
# docs/api/openapi.json built in (GET /api/v1/openapi.json); cmake re-runs when it changes.
file(READ ${CMAKE_SOURCE_DIR}/docs/api/openapi.json RTLS_OPENAPI_JSON)
set_property(DIRECTORY APPEND PROPERTY CMAKE_CONFIGURE_DEPENDS ${CMAKE_SOURCE_DIR}/docs/api/openapi.json)
configure_file(openapi_doc.cc.in ${CMAKE_CURRENT_BINARY_DIR}/openapi_doc.cc @ONLY)
add_library(rtls_server_lib STATIC ${RTLS_SERVER_SOURCES} ${CMAKE_CURRENT_BINARY_DIR}/openapi_doc.cc)
target_include_directories(rtls_server_lib PUBLIC ${CMAKE_SOURCE_DIR})
target_link_libraries(rtls_server_lib
  PUBLIC rtls_core rtls_db rtls_sim rtls_bus Threads::Threads
  PRIVATE nlohmann_json::nlohmann_json PkgConfig::HTTPLIB Boost::headers rtls_warnings)
# httplib's <resolv.h> defines a `_res` macro that breaks Eigen's headers included after it, and
# clang-format (tools/format.sh) sorts <httplib.h> before the project's headers: every file of the
# library sees Eigen first.
target_compile_options(rtls_server_lib PRIVATE -include Eigen/Core)
# The web page's folder in the source tree: the default web_root when the settings name none and no
# web/ folder sits next to the binary.
target_compile_definitions(rtls_server_lib PRIVATE
  RTLS_WEB_ROOT="${CMAKE_SOURCE_DIR}/web" RTLS_VERSION="${PROJECT_VERSION}")

add_executable(rtls-server main.cc)
target_link_libraries(rtls-server PRIVATE rtls_server_lib rtls_warnings)
install(TARGETS rtls-server RUNTIME DESTINATION bin)
