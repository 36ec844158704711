# rtls_bus: the message bus between server nodes (NATS JetStream, Debian libnats-dev). libnats stays
# PRIVATE: bus/bus.h is the only header above it, and nothing outside bus/ includes nats.h.
find_package(PkgConfig REQUIRED)
pkg_check_modules(LIBNATS REQUIRED IMPORTED_TARGET libnats)
add_library(rtls_bus STATIC nats_bus.cc)
rtls_layer(rtls_bus core bus)
target_link_libraries(rtls_bus PUBLIC rtls_core PRIVATE PkgConfig::LIBNATS rtls_warnings)
