# rtls_sim: a site's tags moving and the anchors' reports of them, seeded (no I/O, no clock).
file(GLOB RTLS_SIM_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cc)
add_library(rtls_sim STATIC ${RTLS_SIM_SOURCES})
target_link_libraries(rtls_sim PUBLIC rtls_core PRIVATE rtls_warnings)
