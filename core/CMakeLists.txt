# rtls_core: estimation, no I/O. Sources are globbed so that each model or solver is one file pair.
file(GLOB RTLS_CORE_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cc
     ${CMAKE_CURRENT_SOURCE_DIR}/batch/*.cc)
add_library(rtls_core STATIC ${RTLS_CORE_SOURCES})
target_include_directories(rtls_core PUBLIC ${CMAKE_SOURCE_DIR})
# Eigen and nlohmann-json are in public headers; Ceres only in core/batch/*.cc, so it stays PRIVATE
# and the hot path's translation units never parse its headers.
target_link_libraries(rtls_core PUBLIC Eigen3::Eigen nlohmann_json::nlohmann_json
                      PRIVATE Ceres::ceres rtls_warnings)
